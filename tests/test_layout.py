"""Named layouts: the kernels of harness/filter, harness/sensors and harness/ins index states,
records and columns by name, never by bare offsets."""
import ast
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

KERNEL_PACKAGES = ("filter", "sensors", "ins")


def _offsets(path):
    """Subscripts holding an integer literal of 3 or more (an offset into a layout), except a
    block's width after a name (``Err.DV + 3``) and a modulo over the three axes (``% 3``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Subscript):
            continue
        allowed = set()
        for b in ast.walk(node.slice):
            if isinstance(b, ast.BinOp) and isinstance(b.right, ast.Constant) and (
                    isinstance(b.op, ast.Mod) or (isinstance(b.op, ast.Add) and isinstance(b.left, (ast.Attribute, ast.Name)))):
                allowed.add(id(b.right))
        for c in ast.walk(node.slice):
            if isinstance(c, ast.Constant) and type(c.value) is int and abs(c.value) >= 3 and id(c) not in allowed:
                found.append(f"{path}:{node.lineno}: {ast.unparse(node)}")
                break
    return found


def test_kernels_have_no_bare_numeric_offsets():
    found = []
    for pkg in KERNEL_PACKAGES:
        for f in sorted((ROOT / "harness" / pkg).glob("*.py")):
            found += _offsets(f)
    assert not found, "\n".join(found)


def test_the_check_sees_a_bare_offset(tmp_path):
    f = tmp_path / "k.py"
    f.write_text("def f(F, P):\n    F[3 + 1, 6] = 1.0\n    return P[6:9, 6:9]\n")
    assert len(_offsets(Path(f))) == 2


# the layers, bottom first: a module may import from its own layer and those below it
LAYERS = [
    {"units", "errors", "layout", "specs", "urls", "tables", "timescales", "procs", "shipped", "geoid", "forked"},
    {"ins"},
    {"truth"},
    {"sensors", "integrity"},
    {"logs", "flightlog", "calibration"},
    {"feeds", "ardupilot"},
    {"filter"},
    {"grading", "watchdog", "lockstep"},
    {"outputs", "pacing"},
    {"stepper"},
    {"schema"},
    {"checks"},
    {"config"},
    {"build"},
    {"api"},
    {"cli", "check", "montecarlo", "report", "compare", "allan", "readme", "convert", "__main__", "__init__"},
]
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _imports(path):
    """Every harness module a file imports, at the top or inside functions."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("harness"):
            if node.module == "harness":
                out |= {f"harness.{a.name}" for a in node.names}
            else:
                out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("harness.")}
    return out


def _modules():
    mods = {}
    for f in (ROOT / "harness").rglob("*.py"):
        rel = f.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts)
        mods[name.removesuffix(".__init__")] = f
    return mods


def _layer(module):
    parts = module.split(".")
    return LAYER[parts[1]] if len(parts) > 1 else LAYER["__init__"]


def test_packages_import_only_what_sits_below_them_and_nothing_imports_in_a_circle():
    mods = _modules()
    graph = {m: {i for i in _imports(f) if i in mods} for m, f in mods.items()}
    upward = [f"{m} imports {i}" for m, deps in graph.items() for i in deps if _layer(i) > _layer(m)]
    assert not upward, "\n".join(upward)
    # no circle among modules (a package's __init__ re-exporting lazily is not an import)
    state = {}

    def visit(m, stack):
        state[m] = 1
        for d in graph[m]:
            if state.get(d) == 1:
                raise AssertionError("import circle: " + " -> ".join(stack + [m, d]))
            if d not in state:
                visit(d, stack + [m])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [])


def test_a_run_imports_only_what_it_uses():
    """Start-up counts: a run without plots or MAVLink imports neither matplotlib nor
    pymavlink, dask, scipy.stats or scipy.spatial (about a second and 0.3 s of every start).
    The default flight's lever arms and the filter's start take their rotations from
    mechanization.dcm_from_euler instead (checked against scipy in test_filter)."""
    code = ("import sys, harness; harness.run(None, duration_s=2, keep_series=False); "
            "print(sorted(m for m in ('matplotlib', 'pymavlink', 'dask', 'distributed', 'scipy.stats', "
            "'scipy.spatial') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.strip() == "[]", out


def test_the_sinks_only_write_what_the_navigator_side_produced():
    """Statistics come from the estimates the navigator side produces: the smoother's pass and
    the chi-square gates belong there (filter/, stepper.py), not in the sinks (outputs/ imported
    filter/smoother.py and the gate)."""
    mods = _modules()
    found = [f"{m} imports {i}" for m, f in mods.items() if m.startswith("harness.outputs")
             for i in _imports(f) if i.startswith(("harness.filter", "harness.grading"))]
    assert not found, found


ROOT_ENTRIES = {".ci", ".gitignore", "Makefile", "README.md", "aircraft", "benchmarks", "docs", "examples", "harness",
                "mkdocs.yml", "pyproject.toml", "scenarios", "tests"}


def test_the_repository_root_holds_only_what_belongs_there():
    """The brief's top level, and nothing else tracked (a stray 737_lin.sce was, written by a
    JSBSim linearisation into the working folder)."""
    p = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        return                               # not a git checkout (an unpacked sdist): nothing to compare
    top = {line.split("/")[0] for line in p.stdout.splitlines() if line}
    assert top <= ROOT_ENTRIES, sorted(top - ROOT_ENTRIES)
