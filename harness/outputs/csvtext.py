"""Rows of floats to CSV text, compiled: the bytes Python's ``%`` formatting gives, several
times faster.

Each column has a printf conversion of the four the run's files use: ``%.Nf``, ``%.Ne``,
``%.Ng`` and ``%d``. A field is rounded from y, the double nearest to x 10^k (one correctly
rounded multiplication or division by an exact power of ten). Below 2^52 every half-integer is
a double and rounding is monotonic, so the real x 10^k lies on the same side of each
half-integer as y, or y is that half-integer: then the real value may be a tie or either side
of one, and the field is not guessed at. Its row is marked, and the writer formats it with
Python's ``%`` instead (files.CsvWriter), as it does for infinities and magnitudes beyond 2^52
after scaling; so every byte is what ``%`` would write. A NaN is an empty field.

The kernel holds no Python objects and releases the GIL (``nogil``).
"""
from __future__ import annotations

import math
import re

import numpy as np
from numba import njit

FIXED, SCI, GENERAL, INT = 0, 1, 2, 3
KINDS = {"f": FIXED, "e": SCI, "g": GENERAL, "d": INT}
FIELD_BYTES = 32                    # the longest field a conversion below writes, with its comma
POW10 = np.array([10.0 ** k for k in range(23)])       # exact in binary up to 10^22
TWO52 = 2.0 ** 52


def specs(fmt):
    """(kinds, digits) arrays of a tuple of conversions such as ("%.4f", "%d", "%.5g")."""
    kinds, digits = [], []
    for f in fmt:
        m = re.fullmatch(r"%(?:\.(\d+))?([fegd])", f)
        if m is None:
            raise ValueError(f"unsupported conversion {f!r}")
        kinds.append(KINDS[m.group(2)])
        digits.append(int(m.group(1) or 0) if m.group(2) != "g" else max(1, int(m.group(1) or 6)))
    return np.array(kinds, np.int64), np.array(digits, np.int64)


POW10_INT = np.array([10 ** k for k in range(19)], np.uint64)


@njit(cache=True, nogil=True, inline="always")
def _digits(out, p, v, width):
    """The decimal digits of the integer v >= 0, at least ``width`` of them (zero-padded):
    counted first, then written from the last (unsigned: division by ten is a multiply)."""
    u = np.uint64(v)
    n = 1
    while n < 19 and u >= POW10_INT[n]:
        n += 1
    if n < width:
        n = width
    q = p + n
    ten = np.uint64(10)
    for _ in range(n):
        q -= 1
        out[q] = np.uint8(48) + np.uint8(u % ten)
        u //= ten
    return p + n


@njit(cache=True, nogil=True, inline="always")
def _point(out, p, v, width, after):
    """The digits of v (at least ``width``) with a decimal point before the last ``after``."""
    q = _digits(out, p, v, width)
    if after == 0:
        return q
    for i in range(q, q - after, -1):
        out[i] = out[i - 1]
    out[q - after] = 46
    return q + 1


@njit(cache=True, nogil=True, inline="always")
def _scaled(a, k):
    """The double nearest a 10^k (one rounding), or -1 where 10^|k| is not exact."""
    if 0 <= k <= 22:
        return a * POW10[k]
    if -22 <= k < 0:
        return a / POW10[-k]
    return -1.0


@njit(cache=True, nogil=True, inline="always")
def _round(y):
    """round(Y) for the real Y whose nearest double is y; -1 if that cannot be told from y (y a
    half-integer, or too large)."""
    if not (0.0 <= y < TWO52):
        return -1
    fl = math.floor(y)
    frac = y - fl
    if frac == 0.5:
        return -1
    return np.int64(fl) + (1 if frac > 0.5 else 0)


@njit(cache=True, nogil=True, inline="always")
def _significant(a, n):
    """(r, e) with r the n significant digits of a > 0 as an integer and a ~ r 10^(e - n + 1);
    r = -1 where the rounding cannot be told."""
    e = int(math.floor((math.frexp(a)[1] - 1) * 0.30102999566398120))   # the decimal exponent or one below
    for _ in range(3):                       # corrected against the scaled value
        y = _scaled(a, n - 1 - e)
        if y < 0.0:
            return -1, e
        if y < POW10[n - 1]:
            e -= 1
        elif y >= POW10[n]:
            e += 1
        else:
            r = _round(y)
            if r == np.int64(POW10[n]):
                return np.int64(POW10[n - 1]), e + 1
            return r, e
    return -1, e


@njit(cache=True, nogil=True, inline="always")
def _exponent(out, p, e):
    out[p] = 101                             # e
    out[p + 1] = 45 if e < 0 else 43         # - or +
    return _digits(out, p + 2, abs(e), 2)


@njit(cache=True, nogil=True, inline="always")
def _field(out, p, x, kind, n):
    """Write x at out[p:]; the new end, or -1 when Python must format this one."""
    if x != x:
        return p                                                       # NaN: an empty field
    if math.isinf(x):
        return -1
    neg = math.copysign(1.0, x) < 0.0
    a = abs(x)
    if kind == INT:
        if a >= 9.0e18:
            return -1
        v = np.int64(x)                      # truncation toward zero, as '%d' % x
        if v < 0:
            out[p] = 45
            p += 1
            v = -v
        return _digits(out, p, v, 1)
    if neg:
        out[p] = 45
        p += 1
    if kind == FIXED:
        if n > 22:
            return -1
        r = _round(a * POW10[n])
        if r < 0:
            return -1
        return _point(out, p, r, n + 1, n)
    if n > 17:
        return -1
    if a == 0.0:
        r, e = np.int64(0), 0
    else:
        r, e = _significant(a, n + 1 if kind == SCI else n)
        if r < 0:
            return -1
    if kind == SCI:
        return _exponent(out, _point(out, p, r, n + 1, n), e)
    # GENERAL: n significant digits, fixed for -4 <= e < n, else scientific; trailing zeros go
    if r == 0:
        out[p] = 48
        return p + 1
    keep = n
    while keep > 1 and r % 10 == 0:
        r //= 10
        keep -= 1
    if -4 <= e < n:
        if e < 0:
            out[p], out[p + 1] = 48, 46
            p += 2
            for _ in range(-e - 1):
                out[p] = 48
                p += 1
            return _digits(out, p, r, keep)
        if keep <= e + 1:                     # no fractional digit left
            return _digits(out, p, r * np.int64(POW10[e + 1 - keep]), 1)
        return _point(out, p, r, keep, keep - e - 1)
    return _exponent(out, _point(out, p, r, keep, keep - 1), e)


@njit(cache=True, nogil=True)
def format_rows(data, kinds, digits, out, ends):
    """CSV text of ``data`` (rows, cols) into the uint8 buffer ``out`` (at least rows x cols x
    FIELD_BYTES long). ``ends[i]`` is the end of row i's text (its newline included); a row
    Python must format is left empty and its end given as minus one less than its start.
    Returns the number of bytes written."""
    p = 0
    for i in range(data.shape[0]):
        start = p
        for j in range(data.shape[1]):
            if j > 0:
                out[p] = 44
                p += 1
            p = _field(out, p, data[i, j], kinds[j], digits[j])
            if p < 0:
                break
        if p < 0:
            p = start
            ends[i] = -start - 1
        else:
            out[p] = 10
            p += 1
            ends[i] = p
    return p
