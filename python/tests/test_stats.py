"""ctcr.stats and ctcr.f_test against `ctcr stats`: the same σ, intervals
and p-values, as columns that pandas.DataFrame takes."""

import numpy as np
import pytest

import ctcr

# Two sensors with spread, one single calibration, one series without spread.
SERIES = ["ind"] * 6 + ["hall"] * 5 + ["em"] + ["flat"] * 3 + ["ind"] * 4 + ["hall"] * 4
TUBE = [1] * 6 + [1] * 5 + [1] + [1] * 3 + [2] * 4 + [2] * 4
rng = np.random.default_rng(5)
ALPHA = np.concatenate([
    rng.normal(1.0, 0.01, 6), rng.normal(1.0, 0.03, 5), [0.7], [2.0, 2.0, 2.0],
    rng.normal(-3.0, 0.02, 4), rng.normal(-3.0, 0.05, 4),
])


@pytest.fixture(scope="module")
def stats_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("stats") / "series.csv"
    with open(path, "w") as f:
        f.write("series,tube,alpha_c_deg\n")
        for s, t, a in zip(SERIES, TUBE, ALPHA):
            f.write(f"{s},{t},{float(a)!r}\n")
    return path


def columns_of_equal_length(d):
    lengths = {len(v) for v in d.values()}
    return len(lengths) == 1


@pytest.mark.parametrize("confidence", [0.95, 0.9])
def test_stats_equal_ctcr_stats(cli, stats_csv, confidence):
    expected = cli.json("stats", stats_csv, "--confidence", confidence, "--json", "-", "--quiet")
    got = ctcr.stats(SERIES, TUBE, ALPHA, confidence=confidence)
    assert columns_of_equal_length(got)  # what pandas.DataFrame(got) needs
    k = len(expected["series"])
    rows = [{c: got[c][i] for c in ("series", "tube", "n", "mean_deg", "sigma_deg",
                                     "ci_low_deg", "ci_high_deg")} for i in range(k)]
    assert rows == expected["series"]
    # The N = 1 series follows with NaN σ and the CLI's note; the flat one
    # keeps σ = 0 and says why it has no F-test.
    notes = {(n["series"], n["tube"]): n["reason"] for n in expected["notes"]}
    assert got["series"][k:] == ["em"] and np.isnan(got["sigma_deg"][k])
    assert got["note"][k] == notes[("em", 1)]
    flat = got["series"].index("flat")
    assert got["sigma_deg"][flat] == 0.0 and got["note"][flat] == notes[("flat", 1)]
    assert got["note"][got["series"].index("ind")] == ""


@pytest.mark.parametrize("alternative", ["two-sided", "greater", "less"])
def test_f_test_equals_the_p_value_matrices_of_ctcr_stats(cli, stats_csv, alternative):
    expected = cli.json("stats", stats_csv, "--alternative", alternative, "--json", "-", "--quiet")
    got = ctcr.f_test(SERIES, TUBE, ALPHA, alternative=alternative)
    assert columns_of_equal_length(got)
    for m in expected["p_values"]:
        for i, a in enumerate(m["series"]):
            for j, b in enumerate(m["series"]):
                k = [r for r in range(len(got["p"]))
                     if (got["tube"][r], got["series_a"][r], got["series_b"][r]) == (m["tube"], a, b)]
                assert len(k) == 1
                assert got["p"][k[0]] == m["p"][i][j]
    assert len(got["p"]) == sum(len(m["series"]) ** 2 for m in expected["p_values"])
    # F is the variance ratio.
    r = got["series_a"].index("hall")
    a = ALPHA[[s == "hall" and t == got["tube"][r] for s, t in zip(SERIES, TUBE)]]
    b = ALPHA[[s == got["series_b"][r] and t == got["tube"][r] for s, t in zip(SERIES, TUBE)]]
    assert got["f"][r] == pytest.approx(np.var(a, ddof=1) / np.var(b, ddof=1), rel=1e-12)


def test_stats_take_numpy_and_tuple_columns():
    ref = ctcr.stats(SERIES, TUBE, ALPHA)
    # assert_equal: NaN (the N = 1 series' σ) equals NaN.
    np.testing.assert_equal(ctcr.stats(np.array(SERIES), np.array(TUBE), tuple(ALPHA)), ref)
    np.testing.assert_equal(ctcr.stats(SERIES, np.array(TUBE, dtype=float), ALPHA), ref)


@pytest.mark.parametrize(
    "args, kwargs, words",
    [
        ((SERIES, TUBE, ALPHA), {"confidence": 1.0}, "strictly between 0 and 1"),
        ((SERIES, TUBE[:-1], ALPHA), {}, "one entry per calibration"),
        ((SERIES, [0] + TUBE[1:], ALPHA), {}, "tube[0] is 0, not a tube number"),
        ((SERIES, [1.5] + TUBE[1:], ALPHA), {}, "tube[0] is 1.5"),
        ((SERIES, TUBE, np.where(np.arange(ALPHA.size) == 2, np.nan, ALPHA)), {}, "alpha_c_deg[2] is not a finite number"),
        (([], [], []), {}, "no calibrations"),
    ],
)
def test_bad_columns_raise_value_error(args, kwargs, words):
    with pytest.raises(ValueError) as e:
        ctcr.stats(*args, **kwargs)
    assert words in str(e.value)


def test_unknown_alternative_is_refused():
    with pytest.raises(ValueError, match="two-sided, greater or less"):
        ctcr.f_test(SERIES, TUBE, ALPHA, alternative="both")
