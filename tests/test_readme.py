"""The manual's result tables (README.md and docs/) are the code's: regenerating them from the shipped scenarios
changes nothing (python -m harness.readme --check; make readme rewrites them), and a stale one
is caught."""
import subprocess
import sys

import pytest

from harness import readme
from conftest import ROOT


def _check(*paths):
    return subprocess.run([sys.executable, "-m", "harness.readme", "--check",
                           *[x for p in paths for x in ("--readme", str(p))]],
                          capture_output=True, text=True, cwd=ROOT, timeout=1200)


@pytest.mark.slow
def test_the_readme_tables_are_what_the_shipped_scenarios_give_and_a_stale_one_is_caught(tmp_path):
    # GIVEN the README, and a copy whose shipped-scenarios table says one figure that the code no longer gives
    page = next(p for p in readme.pages() if "<!-- generated: shipped -->" in p.read_text())
    text = page.read_text()
    m = next(x for x in readme.MARK.finditer(text) if x.group("name") == "shipped")
    stale = tmp_path / page.name
    stale.write_text(text.replace(m.group("body"), m.group("body").replace("| psi15 |", "| psi21 |", 1)))
    # WHEN every page and the stale copy are checked (one set of runs of the shipped scenarios)
    p = _check(*readme.pages(), stale)
    # THEN every page is up to date, and the stale copy fails saying how to mend it
    lines = p.stdout.splitlines()
    assert p.returncode == 1, p.stdout + p.stderr
    assert all(f"{q}: up to date" in lines for q in readme.pages()), p.stdout + p.stderr
    assert any(x.startswith(f"{stale}:") and "make readme" in x for x in lines), p.stdout
