"""ctcr.read_session on a folder written by `ctcr run`: its records, and
streams that calibrate to the homes result.json lists."""

import json

import numpy as np
import pytest

import ctcr
from helpers import read_csv


@pytest.fixture(scope="module")
def session(cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("session") / "s"
    cli("run", "--out", out, "--quiet", "--no-report")
    return out


def test_read_session_returns_records_and_streams(session):
    s = ctcr.read_session(session)
    with open(session / "result.json") as f:
        assert s["result"] == json.load(f)
    assert s["info"]["sensor"] == "inductive"
    assert s["info"]["simulation"]["seed"] == 1
    recs = s["recordings"]
    assert {r["tube"] for r in recs} == {1, 2, 3}
    assert all(r["complete"] for r in recs)
    for r in recs[:3]:
        j = read_csv(f"{r['path']}/joint.csv")
        np.testing.assert_array_equal(r["joint_time_s"], j["time_s"])
        np.testing.assert_array_equal(r["joint_alpha_deg"], j["alpha_deg"])
        assert r["signal"].shape == r["signal_time_s"].shape
        assert r["signal_axes"] is None  # inductive: one column


def test_session_streams_calibrate_to_the_homes_in_result_json(session):
    s = ctcr.read_session(session)
    for tube in s["result"]["tubes"]:
        for listed in tube["recordings"]:
            rec = [r for r in s["recordings"] if r["tube"] == tube["tube"]
                   and r["round"] is None and r["folder"] == listed["folder"]]
            assert len(rec) == 1
            r = rec[0]
            c = ctcr.calibrate(r["joint_time_s"], r["joint_alpha_deg"], r["signal_time_s"],
                               r["signal"], sensor=s["info"]["sensor"],
                               signal_delay_s=s["info"]["signal_delay_s"])
            assert c.alpha_c_deg == listed["alpha_c_deg"]
            assert c.alpha_c_std_err_deg == listed["alpha_c_std_err_deg"]


def test_a_folder_that_is_no_session_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="is this a session folder written by `ctcr run`"):
        ctcr.read_session(tmp_path)
