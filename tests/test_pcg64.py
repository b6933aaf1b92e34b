"""core.pcg64 continues a numpy Generator's stream inside kernels: the same numbers, bit for bit, and the Generator
goes on afterwards exactly as if it had drawn them itself (its 32-bit buffer included)."""

from __future__ import annotations

import numpy as np
import pytest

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
