"""Borrowed array views for the hot loop: no reference counting on calls.

Numba increments and decrements (atomically) the reference count of every array
argument of a compiled function on each call; in a loop that calls the plant
dynamics four times a step with a dozen arrays, those atomics cost more than
the dynamics' arithmetic. :func:`unmanaged` returns a view of an array that
carries no memory-info pointer, so those operations become a null test.

Contract: the view must not outlive the array it was made from. The kernel makes
views of its arguments and of arrays it allocates itself, and keeps every
original referenced until the loop is over.
"""

from __future__ import annotations

from . import _jit  # noqa: F401  (installs the keyed JIT cache before any compiled function is defined)
from numba.core import cgutils, types
from numba.extending import intrinsic


@intrinsic
def unmanaged(typingctx, arr):
    """A view of ``arr`` (same type, shape, strides and data) that is not reference counted."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, value=args[0])
        dst = context.make_array(sig.return_type)(context, builder)
        dst.meminfo = cgutils.get_null_value(dst.meminfo.type)
        dst.parent = cgutils.get_null_value(dst.parent.type)
        dst.nitems = src.nitems
        dst.itemsize = src.itemsize
        dst.data = src.data
        dst.shape = src.shape
        dst.strides = src.strides
        return dst._getvalue()

    return arr(arr), codegen


@intrinsic
def flat_load(typingctx, arr, idx):
    """``arr.flat[idx]`` for a contiguous ``arr`` and ``0 <= idx < arr.size``, with no wraparound test (so
    that the compiler sees an affine address and can vectorize the loop around it). For the generated
    lane functions (:mod:`.lanes`) only."""
    if not isinstance(arr, types.Array) or not isinstance(idx, types.Integer):
        return None

    def codegen(context, builder, sig, args):
        a = context.make_array(sig.args[0])(context, builder, value=args[0])
        return builder.load(builder.gep(a.data, [args[1]], inbounds=True))

    return arr.dtype(arr, idx), codegen


@intrinsic
def flat_store(typingctx, arr, idx, value):
    """``arr.flat[idx] = value`` under :func:`flat_load`'s conditions."""
    if not isinstance(arr, types.Array) or not isinstance(idx, types.Integer):
        return None

    def codegen(context, builder, sig, args):
        a = context.make_array(sig.args[0])(context, builder, value=args[0])
        val = context.cast(builder, args[2], sig.args[2], sig.args[0].dtype)
        builder.store(val, builder.gep(a.data, [args[1]], inbounds=True))
        return context.get_dummy_value()

    return types.none(arr, idx, value), codegen
