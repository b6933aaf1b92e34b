"""core.pcg64 continues a numpy Generator's stream inside kernels: the same numbers, bit for bit, and the Generator
goes on afterwards exactly as if it had drawn them itself (its 32-bit buffer included)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from lanechange.core import pcg64


def _warm_up_buffer(rng: np.random.Generator, k: int) -> None:
    """Leave rng in different buffer states: bounded integers draw 32-bit halves (PCG64's has_uint32)."""
    rng.integers(0, 10, size=k)
    rng.random()


@pytest.mark.parametrize("seed", range(6))
def test_random_and_permutations_equal_numpy(seed: int) -> None:
    ours, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
    _warm_up_buffer(ours, seed)
    _warm_up_buffer(theirs, seed)
    m = 5000 + 37 * seed  # masks of several widths, odd lengths
    rows = np.array([1, 2, 5, 6])[: 1 + seed % 4]
    u = np.full(8, -1.0)
    perms = np.full((8, m), -1, dtype=np.int64)
    with pcg64.kernel_state(ours) as st:
        pcg64.random_and_permutations(st, rows, u, perms)
    for r in rows:
        assert u[r] == theirs.random()
        np.testing.assert_array_equal(perms[r], theirs.permutation(m))
    untouched = np.setdiff1d(np.arange(8), rows)
    assert (u[untouched] == -1).all() and (perms[untouched] == -1).all()
    # the Generator goes on in step: doubles, 32-bit halves and bounded integers
    assert ours.random() == theirs.random()
    np.testing.assert_array_equal(ours.permutation(7), theirs.permutation(7))
    np.testing.assert_array_equal(ours.integers(0, 1000, size=5), theirs.integers(0, 1000, size=5))


def test_tiny_permutations_equal_numpy() -> None:
    ours, theirs = np.random.default_rng(99), np.random.default_rng(99)
    for m in (1, 2, 3, 4):
        perms = np.empty((1, m), dtype=np.int64)
        u = np.empty(1)
        with pcg64.kernel_state(ours) as st:
            pcg64.random_and_permutations(st, np.array([0]), u, perms)
        assert u[0] == theirs.random()
        np.testing.assert_array_equal(perms[0], theirs.permutation(m))


@pytest.mark.parametrize("shape", [(1, 1), (3, 7), (5000, 11)])
def test_random_fill_equals_numpy(shape: tuple[int, int]) -> None:
    ours, theirs = np.random.default_rng(5), np.random.default_rng(5)
    _warm_up_buffer(ours, 3)
    _warm_up_buffer(theirs, 3)
    out = np.empty(shape)
    with pcg64.kernel_state(ours) as st:
        pcg64.random_fill(st, out)
    np.testing.assert_array_equal(out, theirs.random(shape))
    np.testing.assert_array_equal(ours.permutation(9), theirs.permutation(9))
    assert ours.standard_normal() == theirs.standard_normal()


def test_other_bit_generators_are_refused() -> None:
    rng = np.random.Generator(np.random.MT19937(1))
    assert not pcg64.supports(rng)
    with pytest.raises(TypeError, match="PCG64"):
        with pcg64.kernel_state(rng):
            pass


@njit
def _mixed_draws(st: np.ndarray, kinds: np.ndarray, bounds: np.ndarray, out: np.ndarray) -> None:
    """out[i] = the i-th draw of kind kinds[i]: 0 random, 1 standard_normal, 2 integers(0, bounds[i])."""
    for i in range(kinds.shape[0]):
        if kinds[i] == 0:
            out[i] = pcg64.random(st)
        elif kinds[i] == 1:
            out[i] = pcg64.standard_normal(st)
        else:
            out[i] = pcg64.integers(st, bounds[i])


@njit
def _generator_draws(rng: np.random.Generator, kinds: np.ndarray, bounds: np.ndarray, out: np.ndarray) -> None:
    """_mixed_draws with numba's own Generator methods (what the searches called before issue 31)."""
    for i in range(kinds.shape[0]):
        if kinds[i] == 0:
            out[i] = rng.random()
        elif kinds[i] == 1:
            out[i] = rng.standard_normal()
        else:
            out[i] = rng.integers(0, bounds[i])


@pytest.mark.parametrize("seed", range(4))
def test_search_draws_equal_numpy_and_numba(seed: int) -> None:
    """random, standard_normal and integers, interleaved as a search interleaves them, give numpy's numbers and
    numba's Generator's, and leave the Generator where both would (the 32-bit buffer of integers included)."""
    gen = np.random.default_rng(1000 + seed)
    n = 20000
    kinds = gen.integers(0, 3, size=n)
    bounds = gen.choice(np.array([1, 2, 3, 7, 10, 1000, 2**31 + 5, 2**32 - 1]), size=n)
    ours, numba_rng, theirs = (np.random.default_rng(seed) for _ in range(3))
    for r in (ours, numba_rng, theirs):
        _warm_up_buffer(r, seed)
    out, out_numba = np.empty(n), np.empty(n)
    with pcg64.kernel_state(ours) as st:
        _mixed_draws(st, kinds, bounds, out)
    _generator_draws(numba_rng, kinds, bounds, out_numba)
    expected = np.array(
        [
            theirs.random() if k == 0 else theirs.standard_normal() if k == 1 else theirs.integers(0, b)
            for k, b in zip(kinds, bounds, strict=True)
        ]
    )
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(out_numba, expected)
    after = [r.integers(0, 1000, size=5) for r in (ours, numba_rng, theirs)]
    np.testing.assert_array_equal(after[0], after[2])
    np.testing.assert_array_equal(after[1], after[2])


def test_standard_normal_tail_and_wedges_equal_numpy() -> None:
    """Enough normals to reach the ziggurat's rarer paths (the wedges and the base layer's tail beyond r)."""
    ours, theirs = np.random.default_rng(77), np.random.default_rng(77)
    n = 400_000
    kinds = np.ones(n, dtype=np.int64)
    out = np.empty(n)
    with pcg64.kernel_state(ours) as st:
        _mixed_draws(st, kinds, kinds, out)
    expected = theirs.standard_normal(n)
    assert np.abs(expected).max() > 3.6541528853610087  # the tail was drawn
    np.testing.assert_array_equal(out, expected)
    assert ours.random() == theirs.random()
