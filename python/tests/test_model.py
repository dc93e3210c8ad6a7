"""Robot.fk and Robot.backbone against `ctcr fk`: the same model, the same
numbers; batches solved in parallel with the GIL released."""

import csv
import pathlib
import threading
import time

import numpy as np
import pytest

import ctcr
from helpers import read_csv

ROBOTS = pathlib.Path(__file__).resolve().parents[2] / "crates" / "model" / "src"


def feasible_configs(robot, n, seed):
    """n random configurations that satisfy the translation constraints
    (beta_1 <= beta_2 <= ... <= 0, tips ordered outermost shortest)."""
    rng = np.random.default_rng(seed)
    lengths = [t["straight_mm"] + t["curved_mm"] for t in robot.tubes]
    k = len(lengths)
    exposed = np.empty((n, k))
    exposed[:, -1] = rng.uniform(20.0, min(150.0, lengths[-1]), n)
    for i in range(k - 2, -1, -1):
        room = min(100.0, lengths[i] - lengths[i + 1])
        exposed[:, i] = exposed[:, i + 1] + rng.uniform(5.0, room, n)
    beta = exposed - np.array(lengths)
    alpha = rng.uniform(-180.0, 180.0, (n, k))
    return alpha, beta


def write_configs(path, alpha, beta):
    k = alpha.shape[1]
    with open(path, "w") as f:
        f.write(",".join([f"alpha{i + 1}_deg" for i in range(k)]
                         + [f"beta{i + 1}_mm" for i in range(k)]) + "\n")
        for a, b in zip(alpha, beta):
            f.write(",".join(repr(float(x)) for x in [*a, *b]) + "\n")


def test_fk_batch_equals_ctcr_fk_configs(cli, tmp_path):
    robot = ctcr.paper_robot()
    alpha, beta = feasible_configs(robot, 300, seed=1)
    beta[7, 0] = 10.0  # a proximal end beyond the base plate: infeasible
    write_configs(tmp_path / "configs.csv", alpha, beta)
    cli("fk", "--configs", tmp_path / "configs.csv", "--out", tmp_path / "out.csv", "--quiet")
    with open(tmp_path / "out.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    got = robot.fk(alpha, beta)
    assert got["tip_mm"].shape == (300, 3) and got["tangent"].shape == (300, 3)
    converged = np.array([r["converged"] == "true" for r in rows])
    np.testing.assert_array_equal(got["converged"], converged)
    assert not converged[7] and converged.sum() == 299
    assert got["error"][7] == rows[7]["error"] and "infeasible joints" in got["error"][7]
    # The CLI writes tips with 9 decimals (mm) and tangents with 12.
    ok = converged
    tip = np.array([[float(r[f"tip_{c}_mm"]) for c in "xyz"] for r in rows])
    tan = np.array([[float(r[f"tangent_{c}"]) for c in "xyz"] for r in rows])
    np.testing.assert_allclose(got["tip_mm"][ok], tip[ok], rtol=0, atol=5.1e-10)
    np.testing.assert_allclose(got["tangent"][ok], tan[ok], rtol=0, atol=5.1e-13)
    assert np.isnan(got["tip_mm"][7]).all()


def test_tolerance_mm_is_the_clis_tolerance_flag(cli, tmp_path):
    # A looser tip tolerance: the same numbers as `--tolerance-mm`, and tips
    # within that tolerance of the default's.
    robot = ctcr.paper_robot()
    alpha, beta = feasible_configs(robot, 50, seed=4)
    write_configs(tmp_path / "configs.csv", alpha, beta)
    cli("fk", "--configs", tmp_path / "configs.csv", "--out", tmp_path / "out.csv",
        "--tolerance-mm", "0.01", "--quiet")
    out = read_csv_rows(tmp_path / "out.csv")
    coarse = robot.fk(alpha, beta, tolerance_mm=0.01)
    tip = np.array([[float(r[f"tip_{c}_mm"]) for c in "xyz"] for r in out])
    np.testing.assert_allclose(coarse["tip_mm"], tip, rtol=0, atol=5.1e-10)
    fine = robot.fk(alpha, beta)["tip_mm"]
    assert np.max(np.linalg.norm(coarse["tip_mm"] - fine, axis=1)) < 0.01
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="not a positive length"):
            robot.fk(alpha, beta, tolerance_mm=bad)


def read_csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_fk_single_equals_ctcr_fk_json(cli):
    robot = ctcr.paper_robot()
    expected = cli.json("fk", "--alpha-deg", "30,-40,10", "--beta-mm", "-300,-200,-100", "--json")
    got = robot.fk([30.0, -40.0, 10.0], [-300.0, -200.0, -100.0])
    assert got["converged"] is True
    assert got["tip_mm"].tolist() == expected["tip_mm"]
    assert got["tangent"].tolist() == expected["tangent"]
    assert got["frame"].tolist() == expected["frame"]
    assert got["uz0_per_m"].tolist() == expected["uz0_per_m"]
    assert got["iterations"] == expected["iterations"]
    assert got["min_singular_value"] == expected["min_singular_value"]
    # One batch row is the same solve as one configuration.
    row = robot.fk(np.array([[30.0, -40.0, 10.0]]), np.array([[-300.0, -200.0, -100.0]]))
    assert row["tip_mm"][0].tolist() == expected["tip_mm"]


def test_backbone_equals_ctcr_fk_backbone(cli, tmp_path):
    robot = ctcr.paper_robot()
    cli("fk", "--alpha-deg", "0,90,-45", "--beta-mm", "-350,-220,-90",
        "--backbone", tmp_path / "bb.csv", "--backbone-step-mm", "2.5", "--quiet")
    expected = read_csv(tmp_path / "bb.csv")
    got = robot.backbone([0, 90, -45], [-350, -220, -90], step_mm=2.5)
    assert set(got) == set(expected)
    np.testing.assert_allclose(got["s_mm"], expected["s_mm"], rtol=0, atol=5.1e-7)
    for c in ("x_mm", "y_mm", "z_mm"):
        np.testing.assert_allclose(got[c], expected[c], rtol=0, atol=5.1e-10)
    # It ends at the tip fk gives: two integrations of one solution with
    # their own steps, each within the model's tip tolerance (0.1 µm).
    tip = robot.fk([0, 90, -45], [-350, -220, -90])["tip_mm"]
    end = [got[c][-1] for c in ("x_mm", "y_mm", "z_mm")]
    np.testing.assert_allclose(end, tip, rtol=0, atol=2e-4)


def test_robot_from_toml_takes_a_path_a_pathlike_or_the_text():
    path = ROBOTS / "paper-3tube.toml"
    text = path.read_text()
    for source in (path, str(path), text):
        r = ctcr.Robot.from_toml(source)
        assert r.n_tubes == 3 and len(r) == 3
        assert r.tubes == ctcr.paper_robot().tubes


def test_robot_file_errors_are_the_clis(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[tube]]\nod_mm = "wide"\n')
    _, message = cli.error_line("fk", "--robot", bad, "--alpha-deg", "0", "--beta-mm", "-1")
    with pytest.raises(ValueError) as e:
        ctcr.Robot.from_toml(bad)
    assert str(e.value) == message
    assert "line 3" in message
    with pytest.raises(ValueError, match="cannot read"):
        ctcr.Robot.from_toml(tmp_path / "missing.toml")


@pytest.mark.parametrize(
    "alpha, beta, words",
    [
        ([0, 0], [-300, -200], "has 3 tubes"),
        (np.zeros((4, 3)), np.zeros((5, 3)), "got shapes (4, 3) and (5, 3)"),
        (np.zeros((4, 2)), np.zeros((4, 2)), "N×3"),
        ([0, np.nan, 0], [-300, -200, -100], "alpha_deg[1] is NaN"),
        ([0, 0, 0], [-300, -200, 100], "infeasible joints"),
    ],
)
def test_bad_joints_raise_value_error(alpha, beta, words):
    with pytest.raises(ValueError) as e:
        ctcr.paper_robot().fk(alpha, beta)
    assert words in str(e.value)


def test_batch_rows_with_nan_are_reported_in_their_row():
    robot = ctcr.paper_robot()
    alpha, beta = feasible_configs(robot, 5, seed=2)
    alpha[3, 1] = np.nan
    got = robot.fk(alpha, beta)
    assert got["converged"].tolist() == [True, True, True, False, True]
    assert got["error"][3] == "alpha_deg[3, 1] is not a finite number"


def test_fk_batch_releases_the_gil():
    # While a worker thread solves a batch, this thread keeps running: with
    # the GIL held for the whole call it would stall for all of it.
    robot = ctcr.paper_robot()
    alpha, beta = feasible_configs(robot, 20000, seed=3)
    start = time.perf_counter()
    robot.fk(alpha, beta)
    duration = time.perf_counter() - start
    worker = threading.Thread(target=robot.fk, args=(alpha, beta))
    stamps = []
    worker.start()
    while worker.is_alive():
        stamps.append(time.perf_counter())
        time.sleep(0.001)
    worker.join()
    assert len(stamps) > 5
    assert np.max(np.diff(stamps)) < 0.5 * duration
