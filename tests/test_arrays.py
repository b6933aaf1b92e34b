"""core.arrays' copies and flat views: the same elements as numpy's, and a strided array refused at typing."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from lanechange.core.arrays import copy_matrix, flat_view


@njit
def _flat_sum(a: np.ndarray) -> float:
    f = flat_view(a)
    total = 0.0
    for j in range(f.shape[0]):
        total += f[j] * (j + 1)
    return total


def test_copy_matrix_copies_every_element() -> None:
    src = np.arange(24.0).reshape(4, 6)
    dst = np.zeros_like(src)
    copy_matrix(dst, src)
    assert np.array_equal(dst, src)


def test_flat_view_walks_the_elements_in_c_order() -> None:
    a = np.arange(12.0).reshape(3, 4)
    assert _flat_sum(a) == float(np.sum(a.ravel() * np.arange(1, 13)))


def test_flat_view_refuses_a_strided_array() -> None:
    with pytest.raises(TypingError, match="not a C-contiguous array"):
        _flat_sum(np.arange(24.0).reshape(4, 6)[:, ::2])
