"""Compiled element-wise array copies, used by kernels instead of numba's slice assignment (``dst[:, :] = src``).

A slice assignment compiles numba's shape-mismatch error message with it, and with that its whole string formatting
(``str``, ``repr``, ``join``): about 4 s of every cold compile for four lines of copying (measured with numba's
"numba:compile" events, issue 20 item 1).  These loops copy the same bits.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import carray, types
from numba.core.errors import TypingError
from numba.extending import intrinsic

from lanechange.core.jit import inline_kernel, kernel


@kernel
def copy_matrix(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[f, i] = src[f, i] for every element; the two have one shape and are C-contiguous.  One flat loop: the
    nested one compiled to four times the code (LLVM vectorised both levels)."""
    d = flat_view(dst)
    s = flat_view(src)
    for j in range(d.shape[0]):
        d[j] = s[j]


@kernel
def copy_vector(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[j] = src[j] for every element; the two have one length."""
    for j in range(dst.shape[0]):
        dst[j] = src[j]


def _stack_intrinsic(dtype: types.Type) -> object:
    """An intrinsic giving a pointer to n elements of `dtype` on the stack of the function being compiled (LLVM
    alloca; LLVM brackets it with a stack save and restore wherever it inlines that function)."""

    @intrinsic
    def stack(typingctx: object, n: types.Integer) -> tuple:
        def codegen(context: object, builder: ir.IRBuilder, signature: object, args: tuple) -> object:
            return builder.alloca(context.get_value_type(dtype), size=args[0])

        return types.CPointer(dtype)(types.intp), codegen

    return stack


_stack_int64 = _stack_intrinsic(types.int64)
_stack_float64 = _stack_intrinsic(types.float64)


@inline_kernel
def stack_table(rows: int, cols: int) -> np.ndarray:
    """A (rows, cols) int64 scratch array on the stack of the function it is inlined into, valid until that
    function returns: per-step index tables without a heap allocation (and its release) every step (issue 20
    item 2).  For the body of a function, never inside a loop, where each pass would take more stack."""
    return carray(_stack_int64(rows * cols), (rows, cols))


@inline_kernel
def stack_indices(n: int) -> np.ndarray:
    """An (n,) int64 scratch array on the stack, as stack_table."""
    return carray(_stack_int64(n), (n,))


@inline_kernel
def stack_floats(n: int) -> np.ndarray:
    """An (n,) float64 scratch array on the stack, as stack_table."""
    return carray(_stack_float64(n), (n,))


@intrinsic
def _data_pointer(typingctx: object, arr: types.Array) -> tuple:
    """The data pointer of a C-contiguous array (another layout is a typing error: its elements are not one run)."""
    if not isinstance(arr, types.Array) or arr.layout != "C":
        raise TypingError(f"flat_view: {arr} is not a C-contiguous array")

    def codegen(context: object, builder: ir.IRBuilder, signature: object, args: tuple) -> object:
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return types.CPointer(arr.dtype)(arr), codegen


@inline_kernel
def flat_view(a: np.ndarray) -> np.ndarray:
    """A C-contiguous array's elements as one vector, a view valid while `a` lives: a.reshape(a.size) without
    numba's reshape, which compiles its error message and string formatting with it."""
    return carray(_data_pointer(a), (a.size,))
