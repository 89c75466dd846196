"""Usage errors of every subcommand are one line on stderr and exit 2 (no usage dump, no traceback)."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("argv", [
    ["frobnicate"],
    ["run", "default", "--method", "foo"],
    ["trace", "default", "--pixel", "5"],
    ["stress", "--bogus"],
    ["gate", "ci", "--no-such-flag"],
    ["run", "default", "--mesh-tolerance", "-1"],
    ["run", "default", "--mesh-tolerance", "1e-3", "--subdivisions", "2"],
])
def test_cli_usage_error_is_one_line(argv):
    p = subprocess.run([sys.executable, "-m", "harness.cli", *argv], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("idm-harness") and "error:" in lines[0]
    assert "Traceback" not in p.stderr
