"""The README's result tables are the code's: regenerating them from the shipped scenarios
changes nothing (python -m harness.readme --check; make readme rewrites them), and a stale one
is caught."""
import subprocess
import sys

import pytest

from harness import readme
from conftest import ROOT


def _check(path):
    return subprocess.run([sys.executable, "-m", "harness.readme", "--check", "--readme", str(path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=1200)


@pytest.mark.slow
def test_the_readme_tables_are_what_the_shipped_scenarios_give_and_a_stale_one_is_caught(tmp_path):
    p = _check(ROOT / "README.md")
    assert p.returncode == 0, p.stdout + p.stderr
    # GIVEN a README whose shipped-scenarios table says one figure that the code no longer gives
    text = (ROOT / "README.md").read_text()
    m = next(x for x in readme.MARK.finditer(text) if x.group("name") == "shipped")
    stale = tmp_path / "README.md"
    stale.write_text(text.replace(m.group("body"), m.group("body").replace("| psi15 |", "| psi21 |", 1)))
    # THEN the check fails and says how to mend it
    p = _check(stale)
    assert p.returncode == 1 and "make readme" in p.stdout, p.stdout + p.stderr
