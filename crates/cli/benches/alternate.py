#!/usr/bin/env python3
"""Wall clock of two `ctcr` binaries on the same command, run in turn.

On a shared VM the speed drifts by tens of percent over minutes, so two
criterion runs taken one after the other do not compare. Running the
binaries alternately, one process each in turn, puts the same drift on
both; the medians then compare.

    python3 crates/cli/benches/alternate.py OLD NEW -- calibrate --sensor hall \
        --signal signal.csv --joint joint.csv

prints each binary's median and 10th percentile (ms) over --runs runs
(default 300). Output of the runs is discarded.
"""

import argparse
import statistics
import subprocess
import sys
import time


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("binaries", nargs="+", help="the ctcr binaries to compare")
    parser.add_argument("--runs", type=int, default=300)
    args, rest = parser.parse_known_args()
    command = rest[1:] if rest[:1] == ["--"] else rest
    if not command:
        parser.error("give the ctcr arguments after --")
    times = {b: [] for b in args.binaries}
    for _ in range(args.runs):
        for b in args.binaries:
            start = time.perf_counter()
            done = subprocess.run([b, *command], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
            times[b].append(time.perf_counter() - start)
            if done.returncode != 0:
                print(f"{b} exited with {done.returncode}", file=sys.stderr)
                return 1
    for b, t in times.items():
        t.sort()
        print(f"{b}: median {statistics.median(t) * 1e3:.3f} ms, "
              f"p10 {t[len(t) // 10] * 1e3:.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
