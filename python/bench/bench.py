"""Benchmarks of the Python binding against the CLI and the Rust call.

1. Forward kinematics of 20,000 random feasible configurations of the
   paper's robot: `Robot.fk` on N x 3 arrays against `ctcr fk --configs`
   (wall time of the whole command, CSV in and out, as a script would run it).
2. `ctcr.calibrate` on a simulated recording: wall time of the call against
   the Rust pipeline's own time (`Calibration.compute_time_s`); the
   difference is the binding's overhead (array checks, copies, result).

Run from the repository root after building the package and the CLI:

    python python/bench/bench.py [--ctcr target/release/ctcr] [--configs 20000]

Timings use time.perf_counter; each fk figure is the best of --repeat
interleaved runs, each calibrate figure of at least 5.
"""

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

import ctcr

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from test_model import feasible_configs, write_configs  # noqa: E402


def best(f, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ctcr", default=os.environ.get("CTCR_BIN", "target/release/ctcr"))
    p.add_argument("--configs", type=int, default=20000)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()

    robot = ctcr.paper_robot()
    alpha, beta = feasible_configs(robot, a.configs, seed=11)
    with tempfile.TemporaryDirectory() as tmp:
        cfg, out = pathlib.Path(tmp) / "configs.csv", pathlib.Path(tmp) / "out.csv"
        write_configs(cfg, alpha, beta)
        # Interleaved, so that load from other processes hits both alike.
        t_py, t_cli = float("inf"), float("inf")
        for _ in range(a.repeat):
            t_py = min(t_py, best(lambda: robot.fk(alpha, beta), 1))
            t_cli = min(t_cli, best(lambda: subprocess.run(
                [a.ctcr, "fk", "--configs", str(cfg), "--out", str(out), "--quiet"],
                check=True), 1))
    print(f"fk, {a.configs} configurations ({os.cpu_count()} cores):")
    print(f"  Python Robot.fk     {t_py:8.3f} s   {a.configs / t_py:9.0f} configurations/s")
    print(f"  ctcr fk --configs   {t_cli:8.3f} s   {a.configs / t_cli:9.0f} configurations/s")
    print(f"  Python / CLI throughput: {t_cli / t_py:.3f}")

    print("calibrate, one simulated recording per sensor:")
    for sensor in ("inductive", "hall", "em"):
        r = ctcr.simulate_recording(sensor, 4)
        args = (r["joint_time_s"], r["joint_alpha_deg"], r["signal_time_s"], r["signal"])
        overheads, walls, rust = [], [], []
        for _ in range(max(a.repeat, 5)):
            t = time.perf_counter()
            c = ctcr.calibrate(*args, sensor=sensor)
            wall = time.perf_counter() - t
            walls.append(wall)
            rust.append(c.compute_time_s)
            overheads.append(wall - c.compute_time_s)
        print(
            f"  {sensor:9s} ({len(args[2])} signal, {len(args[0])} joint samples): "
            f"call {min(walls) * 1e3:7.3f} ms, Rust pipeline {min(rust) * 1e3:7.3f} ms, "
            f"overhead {np.median(overheads) * 1e3:6.3f} ms (median)"
        )


if __name__ == "__main__":
    main()
