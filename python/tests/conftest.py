"""Shared fixtures: the `ctcr` binary built from this tree, to compare with."""

import json
import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def _binary() -> pathlib.Path:
    if os.environ.get("CTCR_BIN"):
        return pathlib.Path(os.environ["CTCR_BIN"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    if not target.is_absolute():
        target = REPO / target
    return target / "debug" / "ctcr"


@pytest.fixture(scope="session")
def ctcr_bin() -> pathlib.Path:
    """The CLI to compare with: CTCR_BIN when set (CI, right after building
    it), else the tree's own, brought up to date first (a binary older than
    the libraries the module was built from would differ from it)."""
    path = _binary()
    if not os.environ.get("CTCR_BIN"):
        subprocess.run(["cargo", "build", "-q", "-p", "ctcr-cli"], cwd=REPO, check=True)
    return path


class Cli:
    """Runs the CLI and returns (exit status, stdout, stderr)."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def __call__(self, *args, check=True):
        p = subprocess.run(
            [str(self.path), *map(str, args)], capture_output=True, text=True
        )
        if check and p.returncode != 0:
            raise AssertionError(f"ctcr {' '.join(map(str, args))}: {p.stderr}")
        return p.returncode, p.stdout, p.stderr

    def json(self, *args):
        return json.loads(self(*args)[1])

    def error_line(self, *args):
        """The one `error: ...` line of a failing command, without the prefix."""
        code, _, err = self(*args, check=False)
        assert code != 0, f"ctcr {args} succeeded"
        lines = [l for l in err.splitlines() if l.startswith("error: ")]
        assert len(lines) == 1, err
        return code, lines[0][len("error: ") :]


@pytest.fixture(scope="session")
def cli(ctcr_bin) -> Cli:
    return Cli(ctcr_bin)
