"""Shortest round-trip formatting of doubles (Ryu), compiled with Numba, for :mod:`ladrc.simulation.csvio`.

:func:`format_double` writes exactly ``repr(x)`` — the shortest decimal that reads
back to the same double (Ryu: Adams, *Ryū: fast float-to-string conversion*,
PLDI 2018; the digit-removal loop and the 128-bit tables below are that paper's
``d2s``), laid out the way Python's ``float.__repr__`` does (``0.001``,
``1e-05``, ``1e+16``, ``-0.0``, ``inf``, ``nan``). The tests compare it with
``repr`` on random bit patterns and on the edge cases.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from numba.cpython.unsafe.numbers import leading_zeros

from ._unmanaged import unmanaged

_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")

_POW5_INV_BITCOUNT = 125
_POW5_BITCOUNT = 125


def _tables() -> tuple[np.ndarray, np.ndarray]:
    """Ryu's 128-bit tables of ``5^-q`` (342 entries) and ``5^i`` (326 entries), as (lo, hi) uint64 pairs."""
    mask = (1 << 64) - 1
    inv = np.empty((342, 2), dtype=np.uint64)
    for q in range(342):
        p = 5**q
        v = (1 << (p.bit_length() - 1 + _POW5_INV_BITCOUNT)) // p + 1
        inv[q] = (v & mask, v >> 64)
    pos = np.empty((326, 2), dtype=np.uint64)
    for i in range(326):
        p = 5**i
        shift = p.bit_length() - _POW5_BITCOUNT
        v = p >> shift if shift >= 0 else p << -shift
        pos[i] = (v & mask, v >> 64)
    return inv, pos


_POW5_INV, _POW5 = _tables()

_U0 = np.uint64(0)
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U4 = np.uint64(4)
_U5 = np.uint64(5)
_U10 = np.uint64(10)
_U32 = np.uint64(32)
_U64 = np.uint64(64)
_U100 = np.uint64(100)
_M32 = np.uint64(0xFFFFFFFF)
_M52 = np.uint64((1 << 52) - 1)
_U52 = np.uint64(52)
_U2047 = np.uint64(2047)
_U63 = np.uint64(63)


@njit(inline="always", **_JIT)
def _umul128(a, b):
    """The 128-bit product of two uint64, as (hi, lo)."""
    a_lo = a & _M32
    a_hi = a >> _U32
    b_lo = b & _M32
    b_hi = b >> _U32
    p00 = a_lo * b_lo
    p01 = a_lo * b_hi
    p10 = a_hi * b_lo
    p11 = a_hi * b_hi
    mid1 = p10 + (p00 >> _U32)
    mid2 = p01 + (mid1 & _M32)
    hi = p11 + (mid1 >> _U32) + (mid2 >> _U32)
    lo = (mid2 << _U32) | (p00 & _M32)
    return hi, lo


@njit(inline="always", **_JIT)
def _mul_shift(m, mul_lo, mul_hi, j):
    """``(m * mul) >> j`` for a 128-bit ``mul`` and ``j >= 64``, as uint64."""
    b0_hi, b0_lo = _umul128(m, mul_lo)
    b2_hi, b2_lo = _umul128(m, mul_hi)
    s_lo = b2_lo + b0_hi
    s_hi = b2_hi + (_U1 if s_lo < b0_hi else _U0)
    shift = j - 64
    if shift == 0:
        return s_lo
    if shift >= 64:
        return s_hi >> np.uint64(shift - 64)
    return (s_lo >> np.uint64(shift)) | (s_hi << np.uint64(64 - shift))


@njit(**_JIT)
def _pow5_factor(value):
    count = 0
    while value > _U0:
        if value % _U5 != _U0:
            break
        value = value // _U5
        count += 1
    return count


@njit(**_JIT)
def _shortest(bits):
    """Ryu ``d2d``: the shortest decimal ``output · 10^exp`` that rounds to the finite nonzero double ``bits``."""
    mantissa = bits & _M52
    exponent = np.int64((bits >> _U52) & _U2047)
    if exponent == 0:
        e2 = 1 - 1023 - 52 - 2
        m2 = mantissa
    else:
        e2 = exponent - 1023 - 52 - 2
        m2 = (_U1 << _U52) | mantissa
    even = (m2 & _U1) == _U0
    accept_bounds = even
    mv = _U4 * m2
    mm_shift = 1 if (mantissa != _U0 or exponent <= 1) else 0
    vm_trailing = False
    vr_trailing = False
    if e2 >= 0:
        q = ((e2 * 78913) >> 18) - (1 if e2 > 3 else 0)
        e10 = q
        k = _POW5_INV_BITCOUNT + (((q * 1217359) >> 19) + 1) - 1
        i = -e2 + q + k
        lo = _POW5_INV_TAB[q, 0]
        hi = _POW5_INV_TAB[q, 1]
        vr = _mul_shift(_U4 * m2, lo, hi, i)
        vp = _mul_shift(_U4 * m2 + _U2, lo, hi, i)
        vm = _mul_shift(_U4 * m2 - _U1 - np.uint64(mm_shift), lo, hi, i)
        if q <= 21:
            if mv % _U5 == _U0:
                vr_trailing = _pow5_factor(mv) >= q
            elif accept_bounds:
                vm_trailing = _pow5_factor(mv - _U1 - np.uint64(mm_shift)) >= q
            else:
                if _pow5_factor(mv + _U2) >= q:
                    vp = vp - _U1
    else:
        q = ((-e2 * 732923) >> 20) - (1 if -e2 > 1 else 0)
        e10 = q + e2
        i = -e2 - q
        k = (((i * 1217359) >> 19) + 1) - _POW5_BITCOUNT
        j = q - k
        lo = _POW5_TAB[i, 0]
        hi = _POW5_TAB[i, 1]
        vr = _mul_shift(_U4 * m2, lo, hi, j)
        vp = _mul_shift(_U4 * m2 + _U2, lo, hi, j)
        vm = _mul_shift(_U4 * m2 - _U1 - np.uint64(mm_shift), lo, hi, j)
        if q <= 1:
            vr_trailing = True
            if accept_bounds:
                vm_trailing = mm_shift == 1
            else:
                vp = vp - _U1
        elif q < 63:
            vr_trailing = (mv & ((_U1 << np.uint64(q)) - _U1)) == _U0
    removed = 0
    last = 0
    if vm_trailing or vr_trailing:
        while True:
            vp10 = vp // _U10
            vm10 = vm // _U10
            if vp10 <= vm10:
                break
            vm_mod = vm - _U10 * vm10
            vr10 = vr // _U10
            vr_mod = vr - _U10 * vr10
            vm_trailing = vm_trailing and vm_mod == _U0
            vr_trailing = vr_trailing and last == 0
            last = np.int64(vr_mod)
            vr = vr10
            vp = vp10
            vm = vm10
            removed += 1
        if vm_trailing:
            while True:
                vm10 = vm // _U10
                vm_mod = vm - _U10 * vm10
                if vm_mod != _U0:
                    break
                vp10 = vp // _U10
                vr10 = vr // _U10
                vr_mod = vr - _U10 * vr10
                vr_trailing = vr_trailing and last == 0
                last = np.int64(vr_mod)
                vr = vr10
                vp = vp10
                vm = vm10
                removed += 1
        if vr_trailing and last == 5 and vr % _U2 == _U0:
            last = 4
        up = (vr == vm and ((not accept_bounds) or (not vm_trailing))) or last >= 5
        output = vr + (_U1 if up else _U0)
    else:
        round_up = False
        vp100 = vp // _U100
        vm100 = vm // _U100
        if vp100 > vm100:
            vr100 = vr // _U100
            round_up = (vr - _U100 * vr100) >= np.uint64(50)
            vr = vr100
            vp = vp100
            vm = vm100
            removed += 2
        while True:
            vp10 = vp // _U10
            vm10 = vm // _U10
            if vp10 <= vm10:
                break
            vr10 = vr // _U10
            round_up = (vr - _U10 * vr10) >= _U5
            vr = vr10
            vp = vp10
            vm = vm10
            removed += 1
        output = vr + (_U1 if (vr == vm or round_up) else _U0)
    return output, e10 + removed


_POW5_INV_TAB = _POW5_INV
_POW5_TAB = _POW5


_DIGIT_PAIRS = np.frombuffer(b"".join(b"%02d" % i for i in range(100)), dtype=np.uint8).copy()
_POW10 = np.array([10**k for k in range(20)], dtype=np.uint64)


@njit(inline="always", **_JIT)
def _count_digits(output):
    """Number of decimal digits of ``output`` (uint64, 0 < output < 10^19)."""
    bitlen = 64 - np.int64(leading_zeros(output))
    nd = (bitlen * 1233) >> 12  # floor(log10(2^bitlen)): the count, or one less
    if output >= _POW10[nd]:
        nd += 1
    return nd


@njit(inline="always", **_JIT)
def _write_digits(output, buf, end):
    """The decimal digits of ``output`` (> 0) into ``buf``, the last one at ``end - 1``, two per
    division and the low eight in a chain of their own."""
    pos = end
    o = np.int64(output)
    if o >= 100000000:
        hi = o // 100000000
        lo = o - hi * 100000000
        for _ in range(4):
            r = lo % 100
            lo = lo // 100
            buf[pos - 1] = _DIGIT_PAIRS[2 * r + 1]
            buf[pos - 2] = _DIGIT_PAIRS[2 * r]
            pos -= 2
        o = hi
    while o >= 100:
        r = o % 100
        o = o // 100
        buf[pos - 1] = _DIGIT_PAIRS[2 * r + 1]
        buf[pos - 2] = _DIGIT_PAIRS[2 * r]
        pos -= 2
    if o >= 10:
        buf[pos - 1] = _DIGIT_PAIRS[2 * o + 1]
        buf[pos - 2] = _DIGIT_PAIRS[2 * o]
    else:
        buf[pos - 1] = 48 + o


@njit(inline="always", **_JIT)
def format_double(x, bits, output, exp, buf, pos):
    """Write ``repr(x)`` (Python's shortest round-trip form) into ``buf`` at ``pos``; return the new end.

    ``bits``: the IEEE bits of ``x`` (uint64); ``output · 10^exp``: its shortest decimal
    (:func:`_shortest`, for finite nonzero ``x``).
    """
    if x != x:
        buf[pos] = 110  # n
        buf[pos + 1] = 97  # a
        buf[pos + 2] = 110  # n
        return pos + 3
    if (bits >> _U63) != _U0:
        buf[pos] = 45  # -
        pos += 1
    if x == np.inf or x == -np.inf:
        buf[pos] = 105  # i
        buf[pos + 1] = 110  # n
        buf[pos + 2] = 102  # f
        return pos + 3
    if x == 0.0:
        buf[pos] = 48  # 0.0
        buf[pos + 1] = 46
        buf[pos + 2] = 48
        return pos + 3
    nd = _count_digits(output)
    decpt = nd + exp  # value = 0.d1 d2 ... x 10^decpt
    if decpt <= -4 or decpt > 16:  # d1.d2...e±XX
        if nd > 1:
            _write_digits(output, buf, pos + nd + 1)  # d1 lands on pos + 1, moved left below
            buf[pos] = buf[pos + 1]
            buf[pos + 1] = 46
            pos += nd + 1
        else:
            buf[pos] = 48 + np.int64(output)
            pos += 1
        buf[pos] = 101  # e
        e = decpt - 1
        if e < 0:
            buf[pos + 1] = 45
            e = -e
        else:
            buf[pos + 1] = 43
        pos += 2
        if e >= 100:
            buf[pos] = 48 + e // 100
            pos += 1
            e = e % 100
        buf[pos] = 48 + e // 10
        buf[pos + 1] = 48 + e % 10
        return pos + 2
    if decpt <= 0:  # 0.000ddd
        buf[pos] = 48
        buf[pos + 1] = 46
        pos += 2
        for i in range(-decpt):
            buf[pos] = 48
            pos += 1
        _write_digits(output, buf, pos + nd)
        return pos + nd
    if decpt >= nd:  # ddd000.0
        _write_digits(output, buf, pos + nd)
        pos += nd
        for i in range(decpt - nd):
            buf[pos] = 48
            pos += 1
        buf[pos] = 46
        buf[pos + 1] = 48
        return pos + 2
    # ddd.ddd: digits one place to the right, then the integer part moved back over the point
    _write_digits(output, buf, pos + nd + 1)
    for i in range(decpt):
        buf[pos + i] = buf[pos + 1 + i]
    buf[pos + decpt] = 46
    return pos + nd + 1


@njit(**_JIT)
def shortest_all(bits, outputs, exps):
    """:func:`_shortest` of every finite nonzero value of ``bits`` (a first pass: keeping Ryu's
    arithmetic apart from the formatting is faster than interleaving them)."""
    for i in range(bits.shape[0]):
        b = bits[i] & ~(_U1 << _U63)
        if b == _U0 or (b >> _U52) == _U2047:
            outputs[i] = _U0
            exps[i] = 0
        else:
            o, e = _shortest(b)
            outputs[i] = o
            exps[i] = e


@njit(**_JIT)
def format_rows(table_, bits_, outputs_, exps_, buf_):
    # Borrowed views: no reference counting on the per-number calls (see ladrc.compiled._unmanaged).
    table = unmanaged(table_)
    bits = unmanaged(bits_)
    outputs = unmanaged(outputs_)
    exps = unmanaged(exps_)
    buf = unmanaged(buf_)
    pos = 0
    rows, cols = table.shape
    for r in range(rows):
        for c in range(cols):
            if c:
                buf[pos] = 44  # ,
                pos += 1
            k = r * cols + c
            pos = format_double(table[r, c], bits[k], outputs[k], exps[k], buf, pos)
        buf[pos] = 10  # \n
        pos += 1
    return pos + 0 * (  # a use of the originals: they stay alive until here
        table_.shape[0] + bits_.shape[0] + buf_.shape[0] + outputs_.shape[0] + exps_.shape[0])


