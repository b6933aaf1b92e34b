"""numpy's default bit generator (PCG64) continued inside kernels: the numbers a numpy Generator would draw, bit for
bit, without a call through the bit generator's function pointer per number.

The particle filter draws tens of thousands of numbers per update (SPEC §6: a low-variance offset and a shuffle per
car, a noise uniform per car and particle scene).  numpy draws them at 10-14 ns apiece, mostly the cost of reaching
the generator through its C interface; here the 128-bit state stays in registers (about 3 ns).  Only what the filter
needs is reproduced, each exactly as numpy 2.x's Generator does it and checked against it in tests/test_pcg64.py:

* ``rng.random()``: the top 53 bits of the next 64-bit output, times 2**-53;
* ``rng.permutation(m)``: ``arange(m)`` shuffled by Fisher-Yates from the back, each index drawn by numpy's
  ``random_interval`` (masked rejection sampling on 32-bit outputs, which PCG64 serves half a 64-bit output at a time
  through its ``has_uint32`` buffer).

The searches (SPEC §7) draw their numbers one at a time, through `random`, `standard_normal` and `integers`, as
numba's own ``Generator`` methods compute them (numba reimplements numpy's distributions on the bit generator's
``next_uint64`` / ``next_uint32`` / ``next_double``, reached through a function pointer per number, about 5 % of a
rollout step): here the bit generator is `_step`, compiled into the caller (issue 31 item 2).  The streams are
numba's, bit for bit, so every episode stays the same (tests/test_golden_episodes.py, tests/test_pcg64.py).

`KernelState` moves a Generator's state into a uint64 array for the kernels and back (PCG64 only; `supports` says
whether a Generator can be used so).  PCG64 is O'Neill's PCG XSL RR 128/64: state = state * MULTIPLIER + increment
(mod 2**128), output = rotr64(high ^ low, high >> 58) of the new state.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r

from lanechange.core.arrays import flat_view
from lanechange.core.jit import internal_kernel, kernel

_MUL_HI = np.uint64(0x2360ED051FC65DA4)
_MUL_LO = np.uint64(0x4385DF649FCCF645)
_WORD = (1 << 64) - 1
_DOUBLE_UNIT = 1.0 / 9007199254740992.0  # 2**-53
_U0 = np.uint64(0)
_U1 = np.uint64(1)
_LOW32 = np.uint64(0xFFFFFFFF)
_SHIFT_DOUBLE = np.uint64(11)
_SHIFT_ROT = np.uint64(58)
_SIXTY_FOUR = np.uint64(64)
_SIXTY_THREE = np.uint64(63)
_THIRTY_TWO = np.uint64(32)
_ZIG_INDEX = np.uint64(0xFF)  # numpy's ziggurat: the low 8 bits pick one of 256 layers,
_ZIG_LAYER_BITS = np.uint64(8)
_ZIG_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)  # then a sign bit and 52 bits of magnitude

# Layout of a kernel state array (uint64): the 128-bit state and increment as (high, low) words, then PCG64's buffered
# half output.
ST_HI, ST_LO, INC_HI, INC_LO, HAS_UINT32, UINTEGER = range(6)
N_STATE = 6


@intrinsic
def _mulhi(typingctx: object, a: types.Type, b: types.Type) -> tuple:
    """The high 64 bits of the 128-bit product of two uint64 (one instruction on x86-64 and arm64)."""
    sig = types.uint64(types.uint64, types.uint64)

    def codegen(context: object, builder: ir.IRBuilder, signature: object, args: list) -> ir.Value:
        wide = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], wide), builder.zext(args[1], wide))
        return builder.trunc(builder.lshr(p, ir.Constant(wide, 64)), ir.IntType(64))

    return sig, codegen


@kernel
def _step(hi: np.uint64, lo: np.uint64, inc_hi: np.uint64, inc_lo: np.uint64) -> tuple:
    """One PCG64 step: the new state (hi, lo) and its 64-bit output."""
    plo = lo * _MUL_LO
    phi = _mulhi(lo, _MUL_LO) + lo * _MUL_HI + hi * _MUL_LO
    nlo = plo + inc_lo
    nhi = phi + inc_hi + (_U1 if nlo < plo else _U0)
    x = nhi ^ nlo
    r = nhi >> _SHIFT_ROT
    return nhi, nlo, (x >> r) | (x << ((_SIXTY_FOUR - r) & _SIXTY_THREE))


@kernel
def random_fill(st: np.ndarray, out: np.ndarray) -> None:
    """out (2-d, C-contiguous) filled as ``rng.random(out=out)`` would, advancing the state st."""
    hi, lo, inc_hi, inc_lo = st[ST_HI], st[ST_LO], st[INC_HI], st[INC_LO]
    flat = flat_view(out)
    for i in range(flat.shape[0]):
        hi, lo, x = _step(hi, lo, inc_hi, inc_lo)
        flat[i] = np.float64(x >> _SHIFT_DOUBLE) * _DOUBLE_UNIT
    st[ST_HI] = hi
    st[ST_LO] = lo


@kernel
def random_and_permutations(st: np.ndarray, rows: np.ndarray, u: np.ndarray, perms: np.ndarray) -> None:
    """For each r of `rows` in turn, ``u[r] = rng.random()`` then ``perms[r] = rng.permutation(perms.shape[1])``
    (fewer than 2**32 elements: numpy's 32-bit path), advancing the state st."""
    hi, lo, inc_hi, inc_lo = st[ST_HI], st[ST_LO], st[INC_HI], st[INC_LO]
    has, buf = st[HAS_UINT32], st[UINTEGER]
    m = perms.shape[1]
    for j in range(rows.shape[0]):
        r = rows[j]
        hi, lo, x = _step(hi, lo, inc_hi, inc_lo)
        u[r] = np.float64(x >> _SHIFT_DOUBLE) * _DOUBLE_UNIT
        for k in range(m):
            perms[r, k] = k
        for i in range(m - 1, 0, -1):
            bound = np.uint64(i)
            mask = bound  # the smallest all-ones mask covering the bound
            mask |= mask >> np.uint64(1)
            mask |= mask >> np.uint64(2)
            mask |= mask >> np.uint64(4)
            mask |= mask >> np.uint64(8)
            mask |= mask >> np.uint64(16)
            while True:
                if has != _U0:  # the high half of the last output, kept by PCG64's next_uint32
                    has = _U0
                    v = buf & mask
                else:
                    hi, lo, x = _step(hi, lo, inc_hi, inc_lo)
                    has = _U1
                    buf = x >> _THIRTY_TWO
                    v = x & _LOW32 & mask
                if v <= bound:
                    break
            t = perms[r, i]
            perms[r, i] = perms[r, v]
            perms[r, v] = t
    st[ST_HI] = hi
    st[ST_LO] = lo
    st[HAS_UINT32] = has
    st[UINTEGER] = buf


@internal_kernel
def next_uint64(st: np.ndarray) -> np.uint64:
    """The bit generator's next 64-bit output (numpy's ``pcg64_next64``), advancing st."""
    hi, lo, x = _step(st[ST_HI], st[ST_LO], st[INC_HI], st[INC_LO])
    st[ST_HI] = hi
    st[ST_LO] = lo
    return x


@internal_kernel
def next_uint32(st: np.ndarray) -> np.uint64:
    """The next 32-bit output (numpy's ``pcg64_next32``): the high half of the last 64-bit output when one is
    buffered, else the low half of a new one, whose high half is buffered."""
    if st[HAS_UINT32] != _U0:
        st[HAS_UINT32] = _U0
        return st[UINTEGER]
    x = next_uint64(st)
    st[HAS_UINT32] = _U1
    st[UINTEGER] = x >> _THIRTY_TWO
    return x & _LOW32


@internal_kernel
def random(st: np.ndarray) -> float:
    """``rng.random()``: the top 53 bits of the next 64-bit output, times 2**-53."""
    return np.float64(next_uint64(st) >> _SHIFT_DOUBLE) * _DOUBLE_UNIT


@internal_kernel
def standard_normal(st: np.ndarray) -> float:
    """``rng.standard_normal()``: numpy's 256-layer ziggurat on 64-bit outputs, written as numba's
    ``random_standard_normal`` (the tables are numba's copy of numpy's ``ziggurat_constants.h``)."""
    while True:
        r = next_uint64(st)
        idx = r & _ZIG_INDEX
        r >>= _ZIG_LAYER_BITS
        sign = r & _U1
        rabs = (r >> _U1) & _ZIG_MANTISSA
        x = rabs * wi_double[idx]
        if sign & _U1:
            x = -x
        if rabs < ki_double[idx]:
            return x  # inside the layer's rectangle: the common case
        if idx == 0:  # the base layer: a draw from the tail beyond r
            while True:
                xx = -ziggurat_nor_inv_r * np.log1p(-random(st))
                yy = -np.log1p(-random(st))
                if yy + yy > xx * xx:
                    if (rabs >> _ZIG_LAYER_BITS) & _U1:
                        return -(ziggurat_nor_r + xx)
                    return ziggurat_nor_r + xx
        elif (fi_double[idx - 1] - fi_double[idx]) * random(st) + fi_double[idx] < np.exp(-0.5 * x * x):
            return x


@internal_kernel
def integers(st: np.ndarray, n: int) -> int:
    """``rng.integers(0, n)`` for 1 <= n < 2**32: Lemire's multiply-and-reject on 32-bit outputs (numpy's and
    numba's ``buffered_bounded_lemire_uint32``); n = 1 draws nothing."""
    bound = np.uint64(n - 1)
    if bound == _U0:
        return 0
    excl = bound + _U1
    m = next_uint32(st) * excl
    leftover = m & _LOW32
    if leftover < excl:  # only then can the product fall in the biased remainder
        threshold = (_LOW32 - bound) % excl
        while leftover < threshold:
            m = next_uint32(st) * excl
            leftover = m & _LOW32
    return np.int64(m >> _THIRTY_TWO)


@internal_kernel
def uniforms_then_normals(st: np.ndarray, out: np.ndarray, n_uniform: int, n_normal: int) -> None:
    """out[:n_uniform] = ``rng.random()`` each, then the next n_normal entries ``rng.standard_normal()`` each,
    advancing st (a world step's random vector, core.step.draw_step_randoms); the uniforms' state stays in
    registers."""
    hi, lo, inc_hi, inc_lo = st[ST_HI], st[ST_LO], st[INC_HI], st[INC_LO]
    for i in range(n_uniform):
        hi, lo, x = _step(hi, lo, inc_hi, inc_lo)
        out[i] = np.float64(x >> _SHIFT_DOUBLE) * _DOUBLE_UNIT
    st[ST_HI] = hi
    st[ST_LO] = lo
    for i in range(n_uniform, n_uniform + n_normal):
        out[i] = standard_normal(st)


def supports(rng: np.random.Generator) -> bool:
    """Whether rng's numbers can be continued here (its bit generator is numpy's PCG64, default_rng's)."""
    return type(rng.bit_generator) is np.random.PCG64


@contextmanager
def kernel_state(rng: np.random.Generator) -> Iterator[np.ndarray]:
    """rng's state as a kernel state array; on leaving the block (normally), rng continues from where the kernels
    left it, as if it had drawn their numbers itself."""
    if not supports(rng):
        raise TypeError(f"lanechange.core.pcg64 continues numpy's PCG64 only, not {type(rng.bit_generator).__name__}")
    d = rng.bit_generator.state
    s, inc = d["state"]["state"], d["state"]["inc"]
    st = np.array([s >> 64, s & _WORD, inc >> 64, inc & _WORD, d["has_uint32"], d["uinteger"]], dtype=np.uint64)
    yield st
    d["state"]["state"] = (int(st[ST_HI]) << 64) | int(st[ST_LO])
    d["has_uint32"] = int(st[HAS_UINT32])
    d["uinteger"] = int(st[UINTEGER])
    rng.bit_generator.state = d
