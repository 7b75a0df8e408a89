import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def harness(*args, cwd=None, timeout=600):
    """Run the real CLI in a subprocess; returns CompletedProcess with text output."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=timeout, env=env)


@pytest.fixture
def run_cli():
    return harness


def assert_one_line_error(p, path, key, allowed):
    """Bad input: exit 2 and one stderr line naming the file, the key and what is allowed."""
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert str(path) in lines[0] and key in lines[0] and allowed in lines[0], lines[0]
