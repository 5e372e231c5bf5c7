"""The codebase's own rules, enforced: ruff (line length 100, bugbear), the layers and node
independence (import-linter, contracts in setup.cfg), and strict types on the pure layers."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT


def tool(name):
    return shutil.which(name) or str(Path(sys.executable).parent / name)


@pytest.mark.parametrize("cmd", [
    ["ruff", "check", "pmech_ros", "tests"],
    ["lint-imports"],
    ["mypy"],
], ids=["ruff", "import-linter", "mypy"])
def test_tool_finds_nothing(cmd):
    r = subprocess.run([tool(cmd[0]), *cmd[1:]], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_layer_check_would_catch_a_climb(tmp_path):
    """A bag module that imports the CLI breaks the layers contract (the check can fail)."""
    tree = tmp_path / "pmech_ros"
    shutil.copytree(ROOT / "pmech_ros", tree, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "setup.cfg", tmp_path / "setup.cfg")
    (tree / "bag" / "climb.py").write_text("from ..cli import common  # noqa: F401\n")
    r = subprocess.run([tool("lint-imports")], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300, env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert r.returncode != 0 and "BROKEN" in r.stdout, r.stdout + r.stderr
