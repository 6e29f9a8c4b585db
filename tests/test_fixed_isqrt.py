"""The PLC integer square root (``ir.isqrt_plc``, what the generated ST computes) equals the
floor square root; the exhaustive check over the DINT range is
``python -m benchmarks.verify_isqrt``."""

import math

from hypothesis import given
from hypothesis import strategies as st

from firmware_model.fixed.ir import DINT_MAX, isqrt_plc


def test_every_square_neighbourhood_of_the_dint_range():
    for k in range(math.isqrt(DINT_MAX) + 2):
        for n in (k * k - 1, k * k, k * k + 1):
            if 0 <= n <= DINT_MAX:
                assert isqrt_plc(n) == math.isqrt(n), n


@given(st.integers(0, DINT_MAX))
def test_random_values(n):
    assert isqrt_plc(n) == math.isqrt(n)
