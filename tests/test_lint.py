"""The lint rules of ruff.toml hold for the whole repository (`ruff check .`)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_ruff_check_passes():
    ruff = shutil.which("ruff", path=str(Path(sys.prefix) / "bin"))
    assert ruff, "ruff is not installed in the venv (requirements.txt pins it; run scripts/setup.sh)"
    run = subprocess.run([ruff, "check", "--no-cache", "--output-format", "concise", ".", "scripts/ros2"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
