"""The sliced gain schedule: the observer gains re-interpolated a slice at a time.

The controller's tables L_x, L_d, L_w (55 scheduled entries on the committed grid) are
interpolated at the estimated (v_x, omega) (``GainSet.interpolate``, MODEL.md §4). On the
S7-1200 that interpolation, done for every entry on every scan, was 22 % of a 10 ms scan in
DINT (docs/firmware.md, "Budget"). The gains change with the vehicle's speed and turn rate,
which move over seconds, so the schedule refreshes them in ``n`` slices: on the k-th scan
that the observer runs, the entries of slice k mod n are re-interpolated at this scan's
(v_x, omega) and the others keep their last value. Every entry is at most n - 1 scans old.
Before the first refresh the gains are the interpolation at rest, (0, 0), which is where the
observer starts (its velocity estimates start at zero).

``schedule_slices`` is the one layout that the float reference (``SlicedGainSchedule``) and
the PLC program (``programs.observers.gain_schedule_block``) both use: the entries sorted by
their peak magnitude and cut into positions of ``n`` entries each; entry j of a position
belongs to slice j. The program stores each position's ``n`` tables as one table, looked up
with the slice number as an offset, so the entries that share a position (and a Q format)
have similar ranges.
"""

from __future__ import annotations

import numpy as np

from firmware_model.gains import TABLE_NAMES as TABLES

__all__ = ["scheduled_entries", "entry_peak", "schedule_slices", "SlicedGainSchedule",
           "RatedGainSchedule", "TABLES"]


def scheduled_entries(gainset) -> list[tuple[str, int, int]]:
    """Every (table, row, column) the observer uses: all columns of each row that is non-zero
    somewhere on the grid (the rows that are zero everywhere are not scheduled)."""
    out = []
    for name in TABLES:
        T = np.asarray(gainset.tables[name], dtype=float)
        for r in range(T.shape[2]):
            if np.any(T[:, :, r, :]):
                out += [(name, r, c) for c in range(T.shape[3])]
    return out


def entry_peak(gainset, entry: tuple[str, int, int]) -> float:
    """The largest |value| of one scheduled entry over the grid."""
    name, r, c = entry
    return float(np.abs(np.asarray(gainset.tables[name], dtype=float)[:, :, r, c]).max())


def schedule_slices(gainset, n: int) -> list[list[tuple[str, int, int]]]:
    """The positions of the sliced schedule: lists of up to ``n`` entries, by descending peak
    magnitude (ties in declaration order); entry j of each position is slice j."""
    if n < 1:
        raise ValueError(f"gain_slices must be >= 1, got {n!r}")
    entries = scheduled_entries(gainset)
    peak = {e: entry_peak(gainset, e) for e in entries}
    order = sorted(entries, key=lambda e: -peak[e])
    return [order[i:i + n] for i in range(0, len(order), n)]


class SlicedGainSchedule:
    """``gain(v_x, omega)`` for ``ObserverHierarchy``: the body-frame gains with slice
    ``k mod n`` re-interpolated on the k-th call (k from 0 after ``reset``); ``n = 1`` is the
    plain interpolation on every call. Returns the held arrays (the next call updates them)."""

    def __init__(self, gainset, n: int):
        self.gainset = gainset
        self.n = int(n)
        self.positions = schedule_slices(gainset, self.n)
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self.current = self.gainset.interpolate(0.0, 0.0)

    @property
    def slot(self) -> int:
        """The slice the next call refreshes."""
        return self.k % self.n

    def __call__(self, v_x: float, omega: float) -> dict[str, np.ndarray]:
        fresh = self.gainset.interpolate(v_x, omega)
        if self.n == 1:
            self.current = fresh
        else:
            j = self.slot
            for pos in self.positions:
                if j < len(pos):
                    name, r, c = pos[j]
                    self.current[name][r, c] = fresh[name][r, c]
        self.k += 1
        return self.current


class RatedGainSchedule:
    """A gain schedule that runs in one slot of a multi-rate frame (docs/firmware.md, "The
    multi-rate program"; ``ir`` module docstring, "Rates"): the caller sets ``tick`` (scans
    since reset) before each call; ``inner`` (a ``SlicedGainSchedule``) advances only on the
    scans with ``tick mod period == phase``, and every other call returns the held gains.
    The PLC program's ``GainSchedule`` block is the same rated block."""

    def __init__(self, inner: SlicedGainSchedule, period: int, phase: int):
        self.inner = inner
        self.period = int(period)
        self.phase = int(phase)
        self.tick = 0

    def reset(self) -> None:
        self.inner.reset()
        self.tick = 0

    def __call__(self, v_x: float, omega: float) -> dict[str, np.ndarray]:
        if self.tick % self.period == self.phase:
            return self.inner(v_x, omega)
        return self.inner.current
