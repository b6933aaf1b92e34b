"""The one compilation setting of every simulation kernel: cached, numpy error model, IEEE-safe fast math."""

from __future__ import annotations

from numba import njit

# No 'nnan'/'ninf': the kernels use +-inf for "no leader" and "unsafe side".
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

kernel = njit(cache=True, error_model="numpy", fastmath=FASTMATH)
