"""Re-seeds python/Cargo.lock from the workspace's Cargo.lock.

python/ is its own Cargo workspace, so it has its own lock file. To keep one
version of each crate it shares with the workspace, its lock is the root's
lock plus the packages only this crate uses (pyo3, numpy, ...), re-resolved
by cargo (which drops what this crate does not use). .ci/run runs this
before building; after a dependency change in the workspace, run it and
commit python/Cargo.lock:

    python3 python/sync_lock.py
"""

import pathlib
import re
import subprocess

HERE = pathlib.Path(__file__).resolve().parent


def packages(text):
    """The [[package]] blocks of a lock file, by name."""
    out = {}
    for block in re.split(r"\n(?=\[\[package\]\]\n)", text):
        m = re.search(r'^name = "([^"]+)"$', block, re.M)
        if block.startswith("[[package]]") and m:
            out.setdefault(m.group(1), []).append(block.strip() + "\n")
    return out


def main():
    root = (HERE.parent / "Cargo.lock").read_text()
    lock = HERE / "Cargo.lock"
    ours = packages(lock.read_text()) if lock.exists() else {}
    shared = packages(root)
    own = [b for name, blocks in sorted(ours.items()) if name not in shared for b in blocks]
    lock.write_text(root.rstrip() + "\n\n" + "\n".join(own))
    # cargo re-resolves: keeps every locked version it can, drops the rest.
    subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--manifest-path", str(HERE / "Cargo.toml")],
        check=True, stdout=subprocess.DEVNULL,
    )


if __name__ == "__main__":
    main()
