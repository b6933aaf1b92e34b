"""Compiled element-wise array copies, used by kernels instead of numba's slice assignment (``dst[:, :] = src``).

A slice assignment compiles numba's shape-mismatch error message with it, and with that its whole string formatting
(``str``, ``repr``, ``join``): about 4 s of every cold compile for four lines of copying (measured with numba's
"numba:compile" events, issue 20 item 1).  These loops copy the same bits.
"""

from __future__ import annotations

import numpy as np

from lanechange.core.jit import kernel


@kernel
def copy_matrix(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[f, i] = src[f, i] for every element; the two have one shape and are C-contiguous.  One flat loop: the
    nested one compiled to four times the code (LLVM vectorised both levels)."""
    d = dst.reshape(dst.size)
    s = src.reshape(src.size)
    for j in range(d.shape[0]):
        d[j] = s[j]


@kernel
def copy_vector(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[j] = src[j] for every element; the two have one length."""
    for j in range(dst.shape[0]):
        dst[j] = src[j]
