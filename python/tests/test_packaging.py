"""The package's contract: stubs for every export, and one version of each
Rust dependency shared with the workspace."""

import ast
import pathlib
import re

import ctcr

PYTHON = pathlib.Path(__file__).resolve().parents[1]


def test_every_export_has_a_stub_and_every_stub_exists():
    tree = ast.parse((PYTHON / "ctcr" / "__init__.pyi").read_text())
    stubbed = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    stubbed |= {n.target.id for n in tree.body if isinstance(n, ast.AnnAssign)}
    exported = set(ctcr.__all__)
    assert exported - stubbed == set()
    assert (stubbed - {"ArrayLike", "FloatArray"}) - exported == set()
    assert (PYTHON / "ctcr" / "py.typed").exists()
    for name in ctcr.__all__:
        assert hasattr(ctcr, name)


def lock_versions(path):
    text = path.read_text()
    versions = {}
    for name, version in re.findall(r'name = "([^"]+)"\nversion = "([^"]+)"', text):
        versions.setdefault(name, set()).add(version)
    return versions


def test_python_lock_uses_the_workspace_versions():
    # python/ is its own Cargo workspace: its lock must resolve every crate
    # it shares with the root workspace to the same version (after a
    # dependency update there, `python3 python/sync_lock.py` re-seeds it).
    root = lock_versions(PYTHON.parent / "Cargo.lock")
    ours = lock_versions(PYTHON / "Cargo.lock")
    differ = {n: (v, root[n]) for n, v in ours.items() if n in root and not v <= root[n]}
    assert differ == {}
