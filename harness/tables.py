"""Numeric tables from text files, checked row by row: the one reader under every log, GNSS
file, trajectory and reference.

Anything malformed is a ``UserError`` of one line naming the file, the line and the column:
binary or non-UTF-8 bytes, a header without data, a short (truncated) line, a field that is not
a number, NaN or infinity, a value outside its physical range. A UTF-8 byte-order mark is
skipped. Large files take numpy's fast parser; the row-by-row walk runs only to name what it
refused (or for tables with fields that may be empty).
"""
from __future__ import annotations

import numpy as np

from harness.errors import UserError

COMMENTS = ("#", "%")
PLAIN_CHECK_MIN = 1000          # a table this long is first checked whole for comments and blank lines


def _read(path, what, n_bytes=-1):
    """The file's bytes (the first ``n_bytes``, or all), refused when missing, unreadable or binary."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(n_bytes)
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except OSError as e:
        raise UserError(f"{path}: cannot be read ({e.strerror or e})") from None
    nul = raw.find(b"\0", 0, 1 << 16)
    if nul >= 0:
        raise UserError(f"{path}: binary data (a NUL byte at offset {nul}); {what} is a text file")
    return raw


def text_lines(path, what):
    """The file's lines, decoded; UserError for a missing, unreadable, binary or non-UTF-8 file."""
    try:
        text = _read(path, what).decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise UserError(f"{path}: not UTF-8 text (byte {e.start}); {what} is a text file") from None
    return text.splitlines()


def head_lines(path, what, n_bytes=1 << 16):
    """The first lines of a file without reading it all (to tell its format; the reader then
    checks it whole): the last line read is dropped when it may be cut."""
    raw = _read(path, what, n_bytes)
    lines = raw.decode("utf-8-sig", errors="replace").splitlines()
    return lines[:-1] if len(raw) == n_bytes and len(lines) > 1 else lines


_NOT_FIRST, _NOT_LAST = frozenset(" \t\r#%"), frozenset(" \t\r")     # indented, a comment; unstripped


def data_lines(lines):
    """(1-based line numbers, lines) of the lines holding data: not blank, not a comment."""
    if len(lines) > PLAIN_CHECK_MIN and all(ln and ln[0] not in _NOT_FIRST and ln[-1] not in _NOT_LAST
                                            for ln in lines):
        return list(range(1, len(lines) + 1)), lines          # every line is data, stripped already
    nums, out = [], []
    for i, ln in enumerate(lines):
        s = ln.strip()
        if s and not s.startswith(COMMENTS):
            nums.append(i + 1)
            out.append(s)
    return nums, out


def split(line, delimiter):
    return [f.strip() for f in line.split(delimiter)] if delimiter else line.split()


def parse(path, what, nums, lines, columns, names, delimiter, *, empty_ok=(), min_rows=1):
    """(values (n, len(columns)), line numbers (n,)) of the data ``lines`` (numbered ``nums``):
    the fields ``columns`` (0-based indices) of each, named ``names`` in messages, every one a
    finite number; a field of a column in ``empty_ok`` may be empty (NaN)."""
    nums = np.asarray(nums, dtype=np.int64)
    if len(lines) < min_rows:
        raise UserError(f"{path}: {len(lines)} data row(s); {what} needs at least {min_rows}")
    d = None
    if not empty_ok:
        try:
            d = np.loadtxt(lines, delimiter=delimiter, usecols=columns, ndmin=2, comments=None)
        except (ValueError, IndexError):
            d = None
    if d is None:
        d, empty = _walk(path, what, nums, lines, columns, names, delimiter, set(empty_ok))
        finite = np.isfinite(d) | empty              # an allowed empty field is NaN, and fine
    else:
        finite = np.isfinite(d)
    if not finite.all():
        i, k = np.argwhere(~finite)[0]
        raise UserError(f"{path}: line {nums[i]}, column {names[k]}: {float(d[i, k])} is not a finite number")
    return d, nums


def within(path, values, nums, name, lo, hi, unit):
    """UserError naming the first line where ``values`` ((n,) or (n, m), NaN passes) leave the
    physical range [lo, hi]; ``name``: the column's name, or one per column."""
    v = np.asarray(values)
    out = (v < lo) | (v > hi)
    if out.any():
        i, *k = np.argwhere(out)[0]
        x = v[i] if v.ndim == 1 else v[i, k[0]]
        col = name if isinstance(name, str) else name[k[0]]
        raise UserError(f"{path}: line {nums[i]}, column {col}: {x:.6g} {unit} is outside the physical range "
                        f"{lo:g} to {hi:g} {unit}")


def _walk(path, what, nums, lines, columns, names, delimiter, empty_ok):
    """(values, the fields left empty where ``empty_ok`` allows it) of every line, or the
    UserError naming the first bad one."""
    need = max(columns) + 1
    out = np.empty((len(lines), len(columns)))
    empty = np.zeros(out.shape, bool)
    for i, ln in enumerate(lines):
        f = split(ln, delimiter)
        if len(f) < need:
            raise UserError(f"{path}: line {nums[i]}: {len(f)} field(s), {what} needs {need}"
                            + (" (the last line is cut short)" if i == len(lines) - 1 else ""))
        for k, c in enumerate(columns):
            s = f[c]
            if s == "" and c in empty_ok:
                out[i, k] = np.nan
                empty[i, k] = True
                continue
            try:
                out[i, k] = float(s)
            except ValueError:
                raise UserError(f"{path}: line {nums[i]}, column {names[k]}: {s[:40]!r} is not a number") from None
    return out, empty


def increasing(path, t, nums, name="t"):
    """UserError naming the line where the time stamps ``t`` stop increasing."""
    bad = np.diff(t) <= 0
    if bad.any():
        i = int(np.argmax(bad)) + 1
        raise UserError(f"{path}: line {nums[i]}, column {name}: time stamps not increasing ({t[i]:.6f} s after "
                        f"{t[i - 1]:.6f} s on line {nums[i - 1]}); sort the file or remove the repeated rows")


def lines_of(path, what):
    """(line numbers, lines) of a file's data lines (``text_lines`` then ``data_lines``); a
    header, if the format has one, is the first."""
    return data_lines(text_lines(path, what))


def delimiter_of(lines):
    """',' when the first data line has a comma, else None (whitespace)."""
    return "," if lines and "," in lines[0] else None
