"""Rounded float arrays as JSON, written by a compiled loop.

A recognition response is mostly numbers: about 3 500 rollout coordinates
rounded to 5 decimals and 1 600 signals rounded to 6. orjson writes each
float's shortest representation, which for these costs more than the rest of
the response. :func:`rounded` writes ``np.round(a, decimals)`` instead as the
integer ``rint(a · 10^decimals)`` with the decimal point put in: the number a
JSON parser reads back is the double nearest that decimal, which is exactly
what ``np.round`` computes (its division by 10^decimals is correctly
rounded too). So the values are ``np.round``'s, bit for bit, signs of zero
included; only their spelling can differ from orjson's (``0.00001`` rather
than ``1e-5``). NaN and infinities are written ``null``, as orjson does for
numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np
import orjson
from numba import njit
from numpy.typing import NDArray

_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), dtype=np.uint8).copy()
"""The two ASCII digits of 0..99, in order."""

MAX_DECIMALS = 9

_EXACT = 2.0**53
"""Largest |rint(x · 10^decimals)| written this way (integers are exact up to it)."""


@njit(cache=True, error_model="numpy")
def _fits(flat, scale):  # pragma: no cover - compiled
    """Whether every finite |x| · scale is below 2^53."""
    for x in flat:
        if math.isfinite(x) and abs(x * scale) >= _EXACT:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _write(flat, shape, decimals, pairs, out):  # pragma: no cover - compiled
    """Write flat (C order, of the given shape) as nested JSON lists into out; its length."""
    scale = 10.0**decimals
    inverse = 1.0 / scale
    unit = np.int64(10**decimals)
    ndim = len(shape)
    last = shape[ndim - 1]
    index = np.zeros(ndim, dtype=np.int64)
    pos = 0
    for _ in range(ndim):
        out[pos] = 91  # [
        pos += 1
    for a in range(flat.size):
        if a > 0:
            wrapped = 0  # the dimensions that end here: closed before the comma, reopened after
            if a % last == 0:
                wrapped = 1
                d = ndim - 2
                index[d] += 1
                while d > 0 and index[d] == shape[d]:
                    index[d] = 0
                    d -= 1
                    index[d] += 1
                    wrapped += 1
            for _ in range(wrapped):
                out[pos] = 93  # ]
                pos += 1
            out[pos] = 44  # ,
            pos += 1
            for _ in range(wrapped):
                out[pos] = 91  # [
                pos += 1
        x = flat[a]
        if not math.isfinite(x):
            out[pos] = 110  # null
            out[pos + 1] = 117
            out[pos + 2] = 108
            out[pos + 3] = 108
            pos += 4
            continue
        r = np.rint(x * scale)
        out[pos] = 45  # -, kept if negative (branch-free: signs are unpredictable)
        pos += math.copysign(1.0, r) < 0.0
        r = abs(r)
        n = np.int64(r)
        whole = np.int64(r * inverse)  # n // unit, near enough, then made exact
        frac = n - whole * unit
        if frac < 0:
            whole -= 1
            frac += unit
        elif frac >= unit:
            whole += 1
            frac -= unit
        if whole < 10:
            out[pos] = 48 + whole
            pos += 1
        else:  # written from the right, then reversed into place
            start = pos
            while whole > 0:
                out[pos] = 48 + whole % 10
                pos += 1
                whole //= 10
            i, j = start, pos - 1
            while i < j:
                out[i], out[j] = out[j], out[i]
                i += 1
                j -= 1
        out[pos] = 46  # .
        pos += 1
        if decimals == 0:
            out[pos] = 48
            pos += 1
            continue
        # the fraction, zero-padded to ``decimals`` digits, two at a time from the right
        end = pos + decimals
        k = end
        while k - pos >= 2:
            two = frac % 100
            frac //= 100
            out[k - 2] = pairs[2 * two]
            out[k - 1] = pairs[2 * two + 1]
            k -= 2
        if k > pos:
            out[k - 1] = 48 + frac % 10
        # drop trailing zeros, keeping one digit (counted without branches)
        zeros = 0
        run = True
        for back in range(1, decimals):
            run &= out[end - back] == 48
            zeros += run
        pos = end - zeros
    for _ in range(ndim):
        out[pos] = 93
        pos += 1
    return pos


def rounded(a: NDArray[np.floating], decimals: int) -> orjson.Fragment:
    """The JSON of ``np.round(a, decimals)`` (a as float64) as nested lists, for
    ``orjson.dumps``.

    Arrays that are empty, 0-dimensional, or hold numbers too large to write this
    way (|a| · 10^decimals ≥ 2^53) are written by orjson.
    """
    if not 0 <= decimals <= MAX_DECIMALS:
        raise ValueError(f"decimals must be in 0..{MAX_DECIMALS}, got {decimals}")
    a = np.asarray(a, dtype=np.float64)
    flat = np.ascontiguousarray(a).reshape(-1)
    if a.ndim == 0 or a.size == 0 or not _fits(flat, 10.0**decimals):
        text = orjson.dumps(np.round(a, decimals), option=orjson.OPT_SERIALIZE_NUMPY)
        return orjson.Fragment(text)
    shape = np.asarray(a.shape, dtype=np.int64)
    # per number at most: sign, 16 integer digits, point, decimals, comma; and at most
    # ndim brackets closed and reopened before it
    size = flat.size * (20 + decimals + 2 * a.ndim) + 2 * a.ndim + 8
    out = np.empty(size, dtype=np.uint8)
    n = _write(flat, shape, decimals, _PAIRS, out)
    return orjson.Fragment(out[:n].tobytes())
