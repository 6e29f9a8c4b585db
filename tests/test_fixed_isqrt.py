"""The PLC integer square root (``ir.isqrt_plc``, what the generated ST computes) equals the
floor square root; the exhaustive check over the DINT range is
``python -m benchmarks.verify_isqrt``."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from benchmarks.verify_isqrt import isqrt_plc_vec
from firmware_model.fixed.ir import DINT_MAX, ISQRT_LEAVES, isqrt_plc


def test_every_square_neighbourhood_of_the_dint_range():
    for k in range(math.isqrt(DINT_MAX) + 2):
        for n in (k * k - 1, k * k, k * k + 1):
            if 0 <= n <= DINT_MAX:
                assert isqrt_plc(n) == math.isqrt(n), n


def test_every_leaf_boundary_and_tangent_point():
    for j, (c, d) in enumerate(ISQRT_LEAVES, start=1):
        lo, m = 4 ** (j - 1), 2 * 4 ** (j - 1)
        hi = min(4 ** j - 1, DINT_MAX)
        for n in (lo, lo + 1, m - 1, m, m + 1, hi - 1, hi):
            assert isqrt_plc(n) == math.isqrt(n), n
            assert c + n // d >= math.isqrt(n), (j, n)   # the guess is never below the root


def test_small_values_exhaustively():
    for n in range(1 << 16):
        assert isqrt_plc(n) == math.isqrt(n), n


def test_vectorised_copy_is_the_same_algorithm():
    rng = np.random.default_rng(0)
    n = np.concatenate([np.arange(0, 5000), rng.integers(0, DINT_MAX + 1, 20000),
                        np.array([DINT_MAX, DINT_MAX - 1, 4 ** 15, 4 ** 15 - 1])])
    y = isqrt_plc_vec(n.astype(np.int64))
    assert [int(v) for v in y] == [isqrt_plc(int(v)) for v in n]


@given(st.integers(0, DINT_MAX))
def test_random_values(n):
    assert isqrt_plc(n) == math.isqrt(n)
