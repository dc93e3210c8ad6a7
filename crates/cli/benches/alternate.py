#!/usr/bin/env python3
"""Wall clock of `ctcr` binaries on the same commands, run in turn.

On a shared VM the speed drifts by tens of percent over minutes, so two
criterion runs taken one after the other do not compare. Running the
binaries alternately, one process each in turn, puts the same drift on
both; the medians then compare.

    python3 crates/cli/benches/alternate.py OLD NEW -- calibrate --sensor hall \
        --signal signal.csv --joint joint.csv

prints each binary's median and 10th percentile (ms) over --runs runs
(default 300). Output of the runs is discarded.

    python3 crates/cli/benches/alternate.py NEW --recordings DIR

times `calibrate` on every recording folder in DIR instead, all in turn:
a folder `SENSOR-NAME` holding `signal.csv` and `joint.csv`, as the
process bench writes them with `CTCR_KEEP_RECORDINGS=DIR cargo bench -p
ctcr-cli --bench process -- --list` (DIR an absolute path). It prints one
line per binary and recording.
"""

import argparse
import os
import statistics
import subprocess
import sys
import time


def commands(args, rest):
    """(label, ctcr arguments) of every command to time."""
    if args.recordings:
        out = []
        for name in sorted(os.listdir(args.recordings)):
            folder = os.path.join(args.recordings, name)
            if not os.path.isfile(os.path.join(folder, "signal.csv")):
                continue
            sensor = name.split("-", 1)[0]
            out.append((name, ["calibrate", "--sensor", sensor,
                               "--signal", os.path.join(folder, "signal.csv"),
                               "--joint", os.path.join(folder, "joint.csv")]))
        return out
    command = rest[1:] if rest[:1] == ["--"] else rest
    return [("", command)] if command else []


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("binaries", nargs="+", help="the ctcr binaries to compare")
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--recordings", help="a folder of recording folders")
    args, rest = parser.parse_known_args()
    if args.recordings and rest:
        parser.error(f"--recordings takes no ctcr arguments: {' '.join(rest)}")
    todo = commands(args, rest)
    if not todo:
        parser.error("give the ctcr arguments after --, or --recordings DIR")
    times = {(b, label): [] for label, _ in todo for b in args.binaries}
    for _ in range(args.runs):
        for label, command in todo:
            for b in args.binaries:
                start = time.perf_counter()
                done = subprocess.run([b, *command], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)
                times[(b, label)].append(time.perf_counter() - start)
                if done.returncode != 0:
                    print(f"{b} {label} exited with {done.returncode}", file=sys.stderr)
                    return 1
    for (b, label), t in times.items():
        t.sort()
        name = f"{b} {label}".rstrip()
        print(f"{name}: median {statistics.median(t) * 1e3:.3f} ms, "
              f"p10 {t[len(t) // 10] * 1e3:.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
