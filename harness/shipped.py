"""What ships with the harness: the aircraft data (``aircraft/``) and the scenarios
(``scenarios/``), found in the installed package (a wheel puts them in ``harness/aircraft`` and
``harness/scenarios``) or, in a checkout, at the repository's top level; and a shipped scenario
found by its name (``harness run circuit``, ``harness scenarios``).
"""
from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def _folder(name):
    """The package's copy (an installed wheel), else the checkout's top-level folder."""
    inside = _PACKAGE / name
    return inside if inside.is_dir() else _PACKAGE.parent / name


def aircraft_dir() -> Path:
    return _folder("aircraft")


def scenarios_dir() -> Path:
    return _folder("scenarios")


def scenario_files():
    """{name: path} of every shipped scenario; the name is its path under scenarios/ without
    ``.yaml`` (``circuit``, ``sky/banked-s-turns``)."""
    root = scenarios_dir()
    if not root.is_dir():
        return {}
    return {p.relative_to(root).with_suffix("").as_posix(): p for p in sorted(root.rglob("*.yaml"))}


def _key(path, key):
    """One top-level key of a scenario file, or None."""
    import yaml
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    return raw.get(key) if isinstance(raw, dict) else None


def find_scenario(word):
    """The shipped scenario a word names, or None: its path under scenarios/ without .yaml
    (``paper/outage-mems``), its file name's stem where one file has it (``outage-mems``), or
    its ``name:`` key (``paper-outage-mems``)."""
    files = scenario_files()
    w = word[:-5] if word.endswith(".yaml") else word
    if w in files:
        return files[w]
    stems = [p for n, p in files.items() if n.rsplit("/", 1)[-1] == w]
    if len(stems) == 1:
        return stems[0]
    named = [p for p in files.values() if _key(p, "name") == w]
    return named[0] if len(named) == 1 else None


def names_like(word, n=3):
    """Shipped scenario names close to a word, for a "did you mean"."""
    import difflib
    return difflib.get_close_matches(word, list(scenario_files()), n=n, cutoff=0.6)


def describe(path):
    """A scenario file's ``description`` (one line), else the first sentence of its leading comment."""
    d = _key(path, "description")
    if isinstance(d, str) and d:
        return d
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    return " ".join(lines).split(". ", 1)[0].rstrip(".")


def table():
    """``harness scenarios``: one line per shipped scenario, its name and what it flies."""
    files = scenario_files()
    if not files:
        return "no shipped scenarios found (looked in harness/scenarios and the checkout's scenarios/)"
    width = max(len(n) for n in files)
    rows = [f"{n:<{width}}  {describe(p)}" for n, p in files.items()]
    example = "circuit" if "circuit" in files else next(iter(files))
    return "\n".join(rows + ["", f"run one by name: harness run {example}  (files in {scenarios_dir()})"])
