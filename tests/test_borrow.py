"""Borrowed arrays (adsmon.core.borrow): the same memory, no reference counting, scalars refused."""

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from adsmon.core.borrow import borrowed, keep_alive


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
