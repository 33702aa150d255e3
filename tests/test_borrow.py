"""Borrowed arrays (adsmon.core.borrow): the same memory, no reference counting, scalars refused."""

import numpy as np
import pytest
from numba import njit, types
from numba.core.datamodel import default_manager
from numba.core.errors import NumbaError, TypingError
from numba.typed import List

from adsmon.core.borrow import BorrowedArray, borrowed, keep_alive


@njit
def _write_through(a, pair):
    b = borrowed(a)
    first, second = borrowed(pair)
    b[0] = 1.5
    first[1] = 2.5
    second[0, 1] = 7
    return b.sum() + first.sum() + second.sum()


@njit
def _local_kept_alive(n):
    owned = (np.arange(n) * 1.0, np.ones((2, n)))
    ramp, ones = borrowed(owned)
    total = 0.0
    for i in range(n):
        total += ramp[i] * ones[1, i]
    keep_alive(owned)
    return total


def test_borrowed_views_write_to_the_owners_memory():
    a, x, y = np.zeros(3), np.zeros(2), np.zeros((2, 2), dtype=np.int64)
    total = _write_through(a, (x, y))
    assert a[0] == 1.5 and x[1] == 2.5 and y[0, 1] == 7
    assert total == pytest.approx(1.5 + 2.5 + 7)


def test_locals_kept_alive_are_read_correctly():
    assert _local_kept_alive(1000) == pytest.approx(999 * 1000 / 2)


def test_in_python_the_value_itself():
    a = np.zeros(3)
    assert borrowed(a) is a and borrowed((a,))[0] is a and keep_alive(a) is False


def test_scalars_are_not_borrowed():
    @njit
    def borrow_a_scalar(v):
        return borrowed(v)

    with pytest.raises(TypingError):
        borrow_a_scalar(1.0)


@njit
def _helper_sum(a):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i]
    return s


@njit
def _hand_to_a_helper(pair):
    first, second = borrowed(pair)
    return _helper_sum(first) + _helper_sum(second)


def test_borrowed_views_carry_no_memory_record_to_count():
    """The views are of a type whose layout has no memory record for numba to count (the point of
    the type): the helper they are handed to is compiled for it."""
    assert _hand_to_a_helper((np.ones(3), np.arange(4.0))) == pytest.approx(9.0)
    borrowed_views = [sig[0] for sig in _helper_sum.signatures if isinstance(sig[0], BorrowedArray)]
    assert len(borrowed_views) == 1
    assert not default_manager[borrowed_views[0]].contains_nrt_meminfo()
    # An ordinary array of the same kind has one: the test can fail.
    assert default_manager[types.Array(types.float64, 1, "C")].contains_nrt_meminfo()


@njit
def _copy_and_slice(a):
    b = borrowed(a)
    row = b[1]  # an ordinary view (null record)
    owned = b[0].copy()  # an ordinary array that owns its memory
    owned[0] = -1.0
    return row.sum(), owned


def test_what_a_borrowed_view_copies_is_owned():
    a = np.arange(6.0).reshape(2, 3)
    row_sum, owned = _copy_and_slice(a)
    assert row_sum == pytest.approx(12.0)
    assert owned.tolist() == [-1.0, 1.0, 2.0] and a[0, 0] == 0.0


def test_a_copy_of_a_borrowed_view_is_an_ordinary_array():
    _copy_and_slice(np.arange(6.0).reshape(2, 3))
    returned = _copy_and_slice.nopython_signatures[0].return_type[1]
    assert isinstance(returned, types.Array) and not isinstance(returned, BorrowedArray)


@njit
def _mixed(a, c):
    b = borrowed(a)
    x = b if c else np.zeros(3)  # one variable, a borrowed or an owned array
    y = b
    for _ in range(2):
        y = y[1:]  # a loop that slices it
    return x.sum() + y.sum() + np.nan_to_num(b).sum()


def test_a_borrowed_view_mixes_with_ordinary_arrays():
    assert _mixed(np.arange(3.0), True) == pytest.approx(3.0 + 2.0 + 3.0)
    assert _mixed(np.arange(3.0), False) == pytest.approx(0.0 + 2.0 + 3.0)


def test_what_would_lose_its_memory_is_refused_at_compile_time():
    @njit
    def return_a_view(a):
        return borrowed(a)

    @njit
    def owned_into_a_borrowed_list(a):
        values = List()
        values.append(borrowed(a)[::2])  # an ordinary view: fine
        values.append(np.ones(3))
        b = List()
        b.append(borrowed(a))
        b.append(np.ones(3))  # owned, typed as borrowed: refused
        return len(values) + len(b)

    @njit
    def a_tuple_with_a_typed_list(a):
        items = List()
        items.append(1.0)
        first, second = borrowed((a, items))
        return len(second)

    for compiled, why in (
        (return_a_view, "cannot be returned to Python"),
        (owned_into_a_borrowed_list, "would no longer keep its memory"),
        (a_tuple_with_a_typed_list, "borrowed"),
    ):
        with pytest.raises(NumbaError, match=why):
            compiled(np.zeros(4))
