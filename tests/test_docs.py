"""The manual: it builds with `mkdocs build --strict` (every link, every docstring reference,
every page in the nav), the README stays a first ten minutes (at most 300 lines), and the
tutorials' notebooks run from top to bottom, their own assertions included."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import ROOT

README_MAX_LINES = 300


def test_the_manual_builds_strict_with_every_page_in_its_nav(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "WARNING" not in r.stderr, r.stderr[-3000:]
    # the API reference came from the docstrings (mkdocstrings), not an empty page
    api = (tmp_path / "site/api/index.html").read_text()
    assert "keep_series" in api and "Nav9" in api
    cfg = yaml.safe_load((ROOT / "mkdocs.yml").read_text().replace("!!python", "#"))

    def pages(nav):
        for item in nav:
            for v in item.values():
                yield from (pages(v) if isinstance(v, list) else [v])
    listed = set(pages(cfg["nav"]))
    on_disk = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*") if p.suffix in (".md", ".ipynb")}
    assert on_disk == listed, f"pages not in mkdocs.yml's nav: {sorted(on_disk - listed)}; missing: {sorted(listed - on_disk)}"


def test_the_readme_is_a_first_ten_minutes_that_points_at_the_manual():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= README_MAX_LINES
    for page in ("docs/scenarios.md", "docs/api.md", "docs/plugins.md", "docs/data.md", "docs/mavlink.md"):
        assert page in text and (ROOT / page).is_file(), page


NOTEBOOKS = sorted((ROOT / "docs/tutorials").glob("*.ipynb"))


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_each_tutorial_runs_from_top_to_bottom(path):
    import nbformat
    from nbclient import NotebookClient
    assert len(NOTEBOOKS) >= 3
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
