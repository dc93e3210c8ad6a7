"""CSV helpers shared by the tests: recordings read and written exactly."""

import csv
import pathlib

import numpy as np


def read_csv(path):
    """A recording's columns by name, parsed with Python's float (correctly
    rounded, as Rust's parser: the same f64 the CLI reads)."""
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    header, data = rows[0], rows[1:]
    return {
        name: np.array([float(r[i]) for r in data], dtype=np.float64)
        for i, name in enumerate(header)
    }


def write_csv(path, columns):
    """Writes columns (name -> array) with repr() numbers (exact round trip)."""
    names = list(columns)
    n = len(columns[names[0]])
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        for i in range(n):
            f.write(",".join(repr(float(columns[c][i])) for c in names) + "\n")


SIGNAL_COLUMNS = {
    "inductive": ["value"],
    "hall": ["bx_mT", "by_mT", "bz_mT"],
    "em": ["x_mm", "y_mm", "z_mm"],
}


def recording_arrays(folder, sensor):
    """(joint_time_s, joint_alpha_deg, signal_time_s, signal) of a folder."""
    j = read_csv(pathlib.Path(folder) / "joint.csv")
    s = read_csv(pathlib.Path(folder) / "signal.csv")
    cols = SIGNAL_COLUMNS[sensor]
    sig = s[cols[0]] if len(cols) == 1 else np.column_stack([s[c] for c in cols])
    return j["time_s"], j["alpha_deg"], s["time_s"], sig
