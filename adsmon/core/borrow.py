"""Borrowed arrays: the kernels' state without numba's reference counting.

Numba counts a reference to an array each time a compiled function takes it as an argument, reads
it out of a tuple or slices it, and releases it again afterwards: an atomic increment and
decrement on the array's memory record. The kernels hand their state (tuples of tens of arrays)
to a few helpers at every step, and this counting had become 40 % of the five-state kernel's
time (perf, the bench_engine flight). :func:`borrowed` gives a kernel views of its arrays that
carry no memory record, so that the counting is a null test.

A borrowed view does not keep its memory alive: borrow only arrays that something else owns for
the whole call (a kernel's arguments, which the caller holds; or locals kept alive by
:func:`keep_alive` after their last use), and never return one to Python.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload


def _strip(context, builder, ty, value):
    """``value`` of numba type ``ty`` with every array's memory record and parent set to null."""
    if isinstance(ty, types.Array):
        array = context.make_array(ty)(context, builder, value=value)
        array.meminfo = cgutils.get_null_value(array.meminfo.type)
        array.parent = cgutils.get_null_value(array.parent.type)
        return array._getvalue()
    if isinstance(ty, types.BaseTuple):
        out = value
        for i, item_ty in enumerate(ty):
            item = builder.extract_value(value, i)
            out = builder.insert_value(out, _strip(context, builder, item_ty, item), i)
        return out
    return value


def _holds_arrays(ty) -> bool:
    if isinstance(ty, types.Array):
        return True
    return isinstance(ty, types.BaseTuple) and any(_holds_arrays(t) for t in ty)


@intrinsic
def _uncounted(typingctx, value):
    if not _holds_arrays(value):
        return None

    def codegen(context, builder, signature, args):
        return _strip(context, builder, signature.args[0], args[0])

    return value(value), codegen


@intrinsic
def _used(typingctx, value):
    def codegen(context, builder, signature, args):
        return ir.Constant(ir.IntType(1), 0)

    return types.boolean(value), codegen


def borrowed(value):
    """The same array, or tuple (nested, named) of arrays, without reference counting.

    In compiled code the views' memory records are null; in Python (``NUMBA_DISABLE_JIT``)
    ``value`` itself.

    Parameters
    ----------
    value : ndarray or tuple
        Arrays that stay alive (owned elsewhere) while the result is in use.

    Returns
    -------
    Same type as ``value``: views of the same memory.
    """
    return value


def keep_alive(value) -> bool:
    """Use ``value`` here (no operation), so that it is not released before this point."""
    return False


@overload(borrowed)
def _borrowed_compiled(value):
    if _holds_arrays(value):
        return lambda value: _uncounted(value)
    return None


@overload(keep_alive)
def _keep_alive_compiled(value):
    return lambda value: _used(value)
