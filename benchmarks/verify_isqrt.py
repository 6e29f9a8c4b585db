"""Exhaustive check of the PLC integer square root (``firmware_model.fixed.ir.isqrt_plc``)
against the exact floor square root over the whole DINT range [0, 2**31 - 1].

    python -m benchmarks.verify_isqrt

Not a test (2**31 values, several minutes). ``tests/test_fixed_isqrt.py`` checks every
k^2 - 1, k^2, k^2 + 1, every leaf boundary and random values in CI, and this vectorised copy
against ``isqrt_plc`` itself.
"""

from __future__ import annotations

import time

import numpy as np

from firmware_model.fixed.ir import DINT_MAX, ISQRT_LEAVES, ISQRT_NEWTON_STEPS


def isqrt_plc_vec(n: np.ndarray) -> np.ndarray:
    """The same algorithm as ``isqrt_plc`` over an int64 array of non-negative values."""
    thresholds = np.array([1 << (2 * j) for j in range(1, 16)], dtype=np.int64)
    j = np.searchsorted(thresholds, n, side="right")   # leaf index: n < 4**(j+1)
    c = np.array([cd[0] for cd in ISQRT_LEAVES], dtype=np.int64)[j]
    d = np.array([cd[1] for cd in ISQRT_LEAVES], dtype=np.int64)[j]
    m = np.maximum(n, 1)
    y = c + m // d
    for _ in range(ISQRT_NEWTON_STEPS):
        y = (y + m // y) // 2
    y = y - (m // y < y)
    return np.where(n <= 0, 0, y)


def main() -> int:
    t0 = time.perf_counter()
    chunk = 1 << 25
    bad = 0
    for start in range(0, DINT_MAX + 1, chunk):
        n = np.arange(start, min(start + chunk, DINT_MAX + 1), dtype=np.int64)
        y = isqrt_plc_vec(n)
        ok = (y * y <= n) & ((y + 1) * (y + 1) > n)
        bad += int(np.count_nonzero(~ok))
    dt = time.perf_counter() - t0
    print(f"isqrt_plc over [0, {DINT_MAX}]: {bad} mismatches against floor(sqrt(n)) "
          f"({dt:.1f} s)")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
