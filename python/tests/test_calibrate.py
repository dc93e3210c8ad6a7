"""ctcr.calibrate against `ctcr calibrate`: the same samples give the same
result, bit for bit; bad arrays are refused with the CLI's kind of message."""

import numpy as np
import pytest

import ctcr
from helpers import recording_arrays, write_csv


@pytest.fixture(scope="module", params=["inductive", "hall", "em"])
def recording(request, cli, tmp_path_factory):
    """A simulated recording written by the CLI, and its arrays."""
    sensor = request.param
    out = tmp_path_factory.mktemp(sensor)
    cli("simulate-recording", "--sensor", sensor, "--seed", 4, "--out", out, "--quiet")
    return sensor, out, recording_arrays(out, sensor)


def test_result_is_identical_to_the_cli_on_the_same_recording(recording, cli):
    # The JSON the CLI writes and to_dict() hold the same keys and the same
    # floats (serde_json writes shortest round-trip decimals).
    sensor, out, arrays = recording
    expected = cli.json(
        "calibrate", "--sensor", sensor, "--signal", out / "signal.csv",
        "--joint", out / "joint.csv", "--json", "-", "--quiet",
    )
    result = ctcr.calibrate(*arrays, sensor=sensor)
    assert result.to_dict() == expected
    assert result.alpha_c_deg == expected["alpha_c_deg"]
    assert result.alpha_c_std_err_deg == expected["alpha_c_std_err_deg"]
    assert list(result.segments_s) == expected["segments_s"]
    assert result.warnings == expected["warnings"]
    # Per-pass results carry the samples used, for plots.
    passes = result.passes
    assert [p["alpha_extremum_deg"] for p in passes] == [
        expected["alpha_cl_deg"], expected["alpha_cr_deg"],
    ]
    assert len(passes[0]["alpha_deg"]) == passes[0]["fit"]["samples"]
    assert result.diagnostics["synced_samples"] > 0


def test_simulate_recording_gives_the_samples_the_cli_writes(recording):
    # One simulator behind both: the same seed gives the same numbers (the
    # CLI writes shortest round-trip decimals, parsed back exactly).
    sensor, _, (jt, ja, st, sig) = recording
    r = ctcr.simulate_recording(sensor, 4)
    np.testing.assert_array_equal(r["joint_time_s"], jt)
    np.testing.assert_array_equal(r["joint_alpha_deg"], ja)
    np.testing.assert_array_equal(r["signal_time_s"], st)
    np.testing.assert_array_equal(r["signal"], sig)
    home = ctcr.calibrate(r["joint_time_s"], r["joint_alpha_deg"], r["signal_time_s"],
                          r["signal"], sensor=sensor).alpha_c_deg
    # Inductive and Hall find the simulated home within hundredths of a degree.
    assert abs(home - r["truth"]["alpha_true_deg"]) < (0.2 if sensor == "em" else 0.02)


def test_options_map_to_the_cli_flags(cli, tmp_path):
    # Millisecond clocks, a known delay, another magnet and a background
    # field: the keyword arguments do what the flags do.
    r = ctcr.simulate_recording("hall", 7, hall_background_mt=[0.2, -0.1, 0.05])
    jt, st = r["joint_time_s"] * 1e3, r["signal_time_s"] * 1e3
    write_csv(tmp_path / "joint.csv", {"time_s": jt, "alpha_deg": r["joint_alpha_deg"]})
    b = r["signal"]
    write_csv(tmp_path / "signal.csv",
              {"time_s": st, "bx_mT": b[:, 0], "by_mT": b[:, 1], "bz_mT": b[:, 2]})
    expected = cli.json(
        "calibrate", "--sensor", "hall", "--signal", tmp_path / "signal.csv",
        "--joint", tmp_path / "joint.csv", "--time-unit", "ms",
        "--signal-delay-s", "0.004", "--magnet-od-mm", "5.2", "--magnet-height-mm", "3.9",
        "--hall-background-mt", "0.2,-0.1,0.05", "--json", "-", "--quiet",
    )
    got = ctcr.calibrate(jt, r["joint_alpha_deg"], st, b, sensor="hall", time_unit="ms",
                         signal_delay_s=0.004, magnet_od_mm=5.2, magnet_height_mm=3.9,
                         hall_background_mt=(0.2, -0.1, 0.05))
    assert got.to_dict() == expected
    assert got.signal_delay_s == 0.004


def test_the_magnet_defaults_to_the_papers_ring():
    # The defaults come from the Rust definition the CLI's flags use.
    od, id_, height = ctcr.PAPER_MAGNET_MM
    assert od > id_ >= 0 and height > 0
    r = ctcr.simulate_recording("hall", 3)
    args = (r["joint_time_s"], r["joint_alpha_deg"], r["signal_time_s"], r["signal"])
    default = ctcr.calibrate(*args, sensor="hall")
    given = ctcr.calibrate(*args, sensor="hall", magnet_od_mm=od, magnet_id_mm=id_,
                           magnet_height_mm=height)
    assert given.to_dict() == default.to_dict()
    other = ctcr.calibrate(*args, sensor="hall", magnet_od_mm=od + 1.0)
    assert other.to_dict() != default.to_dict()


def test_uncalibratable_data_raises_calibration_error_with_the_cli_message(cli, tmp_path):
    # A signal that never changes: read fine, but no home (CLI exit 1).
    r = ctcr.simulate_recording("inductive", 2)
    flat = np.full_like(r["signal"], 1.25)
    write_csv(tmp_path / "joint.csv",
              {"time_s": r["joint_time_s"], "alpha_deg": r["joint_alpha_deg"]})
    write_csv(tmp_path / "signal.csv", {"time_s": r["signal_time_s"], "value": flat})
    code, message = cli.error_line(
        "calibrate", "--sensor", "inductive", "--signal", tmp_path / "signal.csv",
        "--joint", tmp_path / "joint.csv",
    )
    assert code == 1
    with pytest.raises(ctcr.CalibrationError) as e:
        ctcr.calibrate(r["joint_time_s"], r["joint_alpha_deg"], r["signal_time_s"], flat)
    assert str(e.value) == message
    assert not isinstance(e.value, ValueError)
    # What was found before the stop comes along, as the CLI's failure JSON.
    assert e.value.diagnostics["synced_samples"] > 0
    assert e.value.warnings == []


def test_too_short_input_is_a_value_error_with_the_cli_message(cli, tmp_path):
    r = ctcr.simulate_recording("inductive", 2)
    jt, ja = r["joint_time_s"][:3], r["joint_alpha_deg"][:3]
    write_csv(tmp_path / "joint.csv", {"time_s": jt, "alpha_deg": ja})
    write_csv(tmp_path / "signal.csv", {"time_s": r["signal_time_s"], "value": r["signal"]})
    code, message = cli.error_line(
        "calibrate", "--sensor", "inductive", "--signal", tmp_path / "signal.csv",
        "--joint", tmp_path / "joint.csv",
    )
    assert code == 2
    with pytest.raises(ValueError) as e:
        ctcr.calibrate(jt, ja, r["signal_time_s"], r["signal"])
    assert str(e.value) == message
    assert "at least 4" in message


@pytest.fixture(scope="module")
def good():
    r = ctcr.simulate_recording("inductive", 3)
    return r["joint_time_s"], r["joint_alpha_deg"], r["signal_time_s"], r["signal"]


def _with(good, k, value):
    args = list(good)
    args[k] = value
    return args


@pytest.mark.parametrize(
    "k, make, words",
    [
        (1, lambda a: np.column_stack([a, a]), "must be 1-D"),
        (3, lambda s: np.column_stack([s, s]), "not 2 columns"),
        (3, lambda s: s[:-1], "one value (1-D) or one row"),
        (1, lambda a: a[:-1], "one angle per time"),
        (1, lambda a: np.where(np.arange(a.size) == 17, np.nan, a), "joint_alpha_deg[17] is NaN"),
        (2, lambda t: np.where(np.arange(t.size) == 5, np.inf, t), "signal_time_s[5] is NaN or infinite"),
        (3, lambda s: np.where(np.arange(s.size) == 9, np.nan, s), "signal[9] is NaN"),
        (0, lambda t: t[::-1].copy(), "must increase strictly"),
        (2, lambda t: np.concatenate([t[:10], t[9:-1]]), "signal_time_s[10] = "),
        (2, lambda t: t[:0], "signal_time_s is empty"),
        (3, lambda s: ["a"] * s.size, "signal must be an array of numbers"),
    ],
)
def test_bad_arrays_raise_value_error_saying_what_is_wrong(good, k, make, words):
    with pytest.raises(ValueError) as e:
        ctcr.calibrate(*_with(good, k, make(good[k])))
    assert words in str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"sensor": "sonar"}, "unknown sensor kind 'sonar'"),
        ({"time_unit": "min"}, "unknown time unit 'min'"),
        ({"magnet_od_mm": 1.0}, "OD > ID"),
        ({"sensor": "hall", "hall_background_mt": [1, 2]}, "takes three values"),
        ({"hall_background_mt": [0, 0, 0]}, "not to an inductive signal"),
        ({"signal_delay_s": float("nan")}, "signal_delay_s must be a finite number"),
    ],
)
def test_bad_options_raise_value_error(good, kwargs, words):
    with pytest.raises(ValueError) as e:
        ctcr.calibrate(*good, **kwargs)
    assert words in str(e.value)


def test_contiguous_float64_is_read_in_place_and_anything_else_is_converted():
    # input_address goes through the same conversion as every function:
    # a C-contiguous float64 array is read where it lies.
    a = np.linspace(0.0, 1.0, 1000)
    assert ctcr.input_address(a) == a.ctypes.data
    m = np.zeros((100, 3))
    assert ctcr.input_address(m) == m.ctypes.data
    assert ctcr.input_address(m[10:20]) == m[10:20].ctypes.data  # a contiguous view
    for other in (a[::2], a.astype(np.float32), np.asfortranarray(m), m[:, 1]):
        assert ctcr.input_address(other) != other.ctypes.data


def test_converted_inputs_give_the_same_result(good):
    # Lists, float32-free strided views and Fortran order are converted,
    # not misread: the result is the same as from contiguous arrays.
    jt, ja, st, s = good
    ref = ctcr.calibrate(jt, ja, st, s).to_dict()
    wide = np.column_stack([s, np.zeros_like(s)])
    assert ctcr.calibrate(list(jt), list(ja), st, wide[:, 0]).to_dict() == ref
    assert ctcr.calibrate(jt, ja, st, np.asfortranarray(s[:, None])).to_dict() == ref


@pytest.mark.parametrize(
    "k, value",
    [
        (3, np.zeros((0, 3))),
        (3, "zeros(n, 0)"),
        (3, "zeros(n, 2, 2)"),
        (0, None),
        (1, np.array([b"1.0", b"x"])),
        (3, "object"),
        (2, "same"),
        (3, "huge"),
    ],
)
def test_malformed_input_raises_an_exception_never_a_panic(good, k, value):
    # pyo3 turns a Rust panic into PanicException, a BaseException that
    # `except Exception` misses: every input must end in ValueError or
    # CalibrationError instead.
    n = len(good[2])
    value = {
        "zeros(n, 0)": np.zeros((n, 0)),
        "zeros(n, 2, 2)": np.zeros((n, 2, 2)),
        "object": np.array([object()] * n),
        "same": np.full(n, 5.0),
        "huge": np.full(n, 1e308) * np.linspace(0.9, 1.0, n),
    }.get(value, value) if isinstance(value, str) else value
    with pytest.raises((ValueError, ctcr.CalibrationError)):
        ctcr.calibrate(*_with(good, k, value))


def test_an_empty_batch_and_odd_shapes_do_not_break_fk():
    robot = ctcr.paper_robot()
    empty = robot.fk(np.zeros((0, 3)), np.zeros((0, 3)))
    assert empty["tip_mm"].shape == (0, 3) and empty["converged"].shape == (0,)
    for a in (np.zeros((2, 3, 1)), np.zeros(0), [[1, 2], [4, 5]]):
        with pytest.raises(ValueError):
            robot.fk(a, np.zeros((2, 3)))
