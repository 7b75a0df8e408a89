"""Named layouts: the kernels of harness/filter, harness/sensors and harness/ins index states,
records and columns by name, never by bare offsets."""
import ast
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
