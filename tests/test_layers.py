"""The layers of the README's code map hold (import-linter, contracts in pyproject.toml), and a
wrong import breaks them: a test that cannot fail would prove nothing."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ground", "companion", "sitl", "cloudtrack")


def _lint(root: Path) -> subprocess.CompletedProcess:
    lint = Path(sys.executable).with_name("lint-imports")
    return subprocess.run([str(lint), "--no-cache", "--config", str(root / "pyproject.toml")],
                          cwd=root, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(root)})


def _copy_tree(dst: Path) -> Path:
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")
    return dst


def test_the_project_keeps_every_layer_contract():
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


CORE = "companion.core decides on explicit time"
"""The core imports the node, which imports the laws: what breaks the laws' purity breaks it too."""


@pytest.mark.parametrize("module, bad_import, contracts", [
    ("companion/control/field.py", "import asyncio", ("companion.control is the paper's math", CORE)),
    ("companion/control/guidance.py", "import companion.swarm.bus",
     ("companion.control is the paper's math", CORE)),
    ("companion/node.py", "import sitl.fleet", ("a layer imports only the layers below it",)),
    ("sitl/fleet.py", "import companion.node", ("a layer imports only the layers below it",)),
    ("cloudtrack/scenario.py", "import ground.report.summary", ("a layer imports only the layers below it",)),
    ("companion/core.py", "import time", (CORE,)),
    ("companion/swarm/inbox.py", "import companion.swarm.bus", (CORE,)),
    ("sitl/vehicle_model.py", "import socket", ("sitl's vehicle model, cloud and sensor are pure",)),
])
def test_a_wrong_import_breaks_its_contract(tmp_path, module, bad_import, contracts):
    tree = _copy_tree(tmp_path)
    path = tree / module
    text = path.read_text()
    head, sep, rest = text.partition("from __future__ import annotations\n")
    path.write_text(head + sep + bad_import + "\n" + rest if sep else bad_import + "\n" + text)
    result = _lint(tree)
    assert result.returncode != 0, result.stdout
    assert f"{len(contracts)} broken" in result.stdout, result.stdout
    broken_section = result.stdout.partition("Broken contracts")[2]
    assert all(c in broken_section for c in contracts), result.stdout
