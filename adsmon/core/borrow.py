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

The views are of their own numba type, :class:`BorrowedArray`, whose memory record is a plain
pointer: numba then emits no counting call at all for them. (A null record in an ordinary array
type still costs a call per count, which numba keeps out of line; that was 13 % of the five-state
kernel's time once the records were null.) What a borrowed view slices or copies is an ordinary
array again: a slice is a view with a null record (counted, cheaply), a copy owns its memory.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils, errors
from numba.core.datamodel import default_manager, models
from numba.core.imputils import lower_cast
from numba.extending import box, intrinsic, overload, register_model


class BorrowedArray(types.Array):
    """An array view whose memory is owned elsewhere: no reference counting (see the module doc)."""

    def __init__(self, dtype, ndim, layout, readonly=False, aligned=True):
        kind = ("readonly " if readonly else "") + ("" if aligned else "unaligned ")
        name = f"borrowed {kind}array({dtype}, {ndim}d, {layout})"
        super().__init__(dtype, ndim, layout, readonly=readonly, name=name, aligned=aligned)

    def __repr__(self) -> str:
        readonly, aligned = not self.mutable, self.aligned
        return f"BorrowedArray({self.dtype}, {self.ndim}, {self.layout!r}, {readonly}, aligned={aligned})"


@register_model(BorrowedArray)
class _BorrowedArrayModel(models.StructModel):
    """numba's array layout, the memory record typed as a plain pointer (so never counted)."""

    def __init__(self, dmm, fe_type):
        members = [
            ("meminfo", types.voidptr),
            ("parent", types.pyobject),
            ("nitems", types.intp),
            ("itemsize", types.intp),
            ("data", types.CPointer(fe_type.dtype)),
            ("shape", types.UniTuple(types.intp, fe_type.ndim)),
            ("strides", types.UniTuple(types.intp, fe_type.ndim)),
        ]
        super().__init__(dmm, fe_type, members)


def _rebuild(context, builder, fromty, toty, value, null_record=False):
    """The same array struct under another array type (the layouts are the same, field by field);
    with ``null_record`` its memory record and parent null."""
    old = cgutils.create_struct_proxy(fromty)(context, builder, value=value)
    new = cgutils.create_struct_proxy(toty)(context, builder)
    for field in ("meminfo", "parent", "nitems", "itemsize", "data", "shape", "strides"):
        item = getattr(old, field)
        if null_record and field in ("meminfo", "parent"):
            item = cgutils.get_null_value(item.type)
        setattr(new, field, item)
    return new._getvalue()


@lower_cast(BorrowedArray, types.Array)
def _borrowed_as_ordinary(context, builder, fromty, toty, value):
    """A borrowed view where an ordinary one is expected (``b if c else np.zeros(3)``, a loop that
    slices it): an ordinary view with a null record, as a slice of it is."""
    return _rebuild(context, builder, fromty, toty, value)


@lower_cast(BorrowedArray, BorrowedArray)
def _borrowed_as_borrowed(context, builder, fromty, toty, value):
    return _rebuild(context, builder, fromty, toty, value)


@lower_cast(types.Array, BorrowedArray)
def _owned_as_borrowed(context, builder, fromty, toty, value):
    # An owned array typed as borrowed would no longer be counted: freed while still in use.
    raise errors.NumbaTypeError(f"{fromty} cannot become {toty}: it would no longer keep its memory")


@box(BorrowedArray)
def _box_borrowed(typ, value, c):
    raise errors.NumbaTypeError(f"{typ} cannot be returned to Python: it does not keep its memory alive")


def _borrowed_type(ty):
    """The numba type of ``ty`` with every array borrowed."""
    if isinstance(ty, BorrowedArray):
        return ty
    if isinstance(ty, types.Array):
        return BorrowedArray(ty.dtype, ty.ndim, ty.layout, readonly=not ty.mutable, aligned=ty.aligned)
    if isinstance(ty, types.BaseTuple):
        pyclass = ty.instance_class if isinstance(ty, types.BaseNamedTuple) else None
        return types.BaseTuple.from_types([_borrowed_type(t) for t in ty], pyclass)
    return ty


def _borrow_value(context, builder, ty, new_ty, value):
    """``value`` of numba type ``ty`` under ``new_ty`` (its borrowed twin: the same LLVM layout),
    every array's memory record and parent set to null."""
    if isinstance(ty, types.Array):
        return _rebuild(context, builder, ty, new_ty, value, null_record=True)
    if isinstance(ty, types.BaseTuple):
        out = cgutils.get_null_value(context.get_value_type(new_ty))
        for i, (item_ty, new_item_ty) in enumerate(zip(ty, new_ty)):
            item = builder.extract_value(value, i)
            out = builder.insert_value(out, _borrow_value(context, builder, item_ty, new_item_ty, item), i)
        return out
    return value


def _holds_arrays(ty) -> bool:
    if isinstance(ty, types.Array):
        return True
    return isinstance(ty, types.BaseTuple) and any(_holds_arrays(t) for t in ty)


def _counted_non_array(ty) -> bool:
    """``ty`` holds a counted object that is not an array (a typed list...): the view of a tuple
    would hand it on uncounted and release it twice."""
    if isinstance(ty, types.Array):
        return False
    if isinstance(ty, types.BaseTuple):
        return any(_counted_non_array(t) for t in ty)
    return default_manager[ty].contains_nrt_meminfo()


@intrinsic
def _uncounted(typingctx, value):
    if not _holds_arrays(value) or _counted_non_array(value):
        return None

    def codegen(context, builder, signature, args):
        return _borrow_value(context, builder, signature.args[0], signature.return_type, args[0])

    return _borrowed_type(value)(value), codegen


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
    Views of the same memory, of the same Python type as ``value``; in compiled code each array is a
    :class:`BorrowedArray`. Never store one in a container, return it to Python (refused at compile
    time) or let an owned array take its type (refused); a tuple that holds counted objects other
    than arrays is refused.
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
