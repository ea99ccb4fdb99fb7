"""The console script starts and maps errors to one line + exit code 1."""

from __future__ import annotations

import subprocess
import sys


def run_geovo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "geovo", *args], capture_output=True, text=True, timeout=300
    )


def test_help_lists_commands():
    r = run_geovo("--help")
    assert r.returncode == 0, r.stderr
    assert "evaluate" in r.stdout
