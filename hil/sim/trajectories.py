"""Reference trajectories with analytic derivatives (MODEL.md §6).

Each trajectory gives position, velocity and acceleration at time t, from which the reference
heading theta_r = atan2(y', x'), speed v_r and yaw rate omega_r = (x' y'' - y' x'') / v_r^2
follow. ``scale`` is the size that the paper's "5 %" noise on X and Y refers to.

Two shapes: ``pva(t)`` at one time, ``pva_array(t)`` over an array of times with the same bits.
Circle, figure-eight and line write their formula once over an arithmetic namespace
(``hil.sim.shapes``: ``math`` for a float, numpy for an array, numpy's cos/sin only where they
give the bits of ``math`` on this machine); any other trajectory (waypoints, a subclass with a
``pva`` of its own) is evaluated point by point. :class:`BatchedReference` gives x_r, y_r and
the heading of B trajectories over a run's time grid (``hil.sim.batch.run_batch``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from hil.sim.shapes import ARRAY, SCALAR, numpy_matches_math

__all__ = ["Trajectory", "Circle", "FigureEight", "Line", "Waypoints", "from_dict",
           "BatchedReference"]


class Trajectory:
    """Base: subclasses define ``pva(t) -> (x, y, dx, dy, ddx, ddy)`` and ``scale``."""

    scale: float = 10.0

    def pva(self, t: float) -> tuple[float, float, float, float, float, float]:
        raise NotImplementedError

    def position(self, t: float) -> tuple[float, float]:
        p = self.pva(t)
        return p[0], p[1]

    def heading(self, t: float) -> float:
        p = self.pva(t)
        return math.atan2(p[3], p[2])

    def speed_and_yaw_rate(self, t: float) -> tuple[float, float]:
        _, _, dx, dy, ddx, ddy = self.pva(t)
        v2 = dx * dx + dy * dy
        v = math.sqrt(v2)
        return v, ((dx * ddy - dy * ddx) / v2 if v2 > 1e-12 else 0.0)

    def peak_wheel_speed(self, track_spacing: float, radius: float, duration: float) -> float:
        """max over [0, duration] of (v_r + B/2 |omega_r|) / r: the wheel-speed noise scale."""
        ts = np.linspace(0.0, duration, 2001)
        peak = 0.0
        for t in ts:
            v, w = self.speed_and_yaw_rate(float(t))
            peak = max(peak, (v + 0.5 * track_spacing * abs(w)) / radius)
        return peak

    def pva_array(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """``pva`` over an array of times: six arrays, the bits of ``pva(t_k)`` at each t_k."""
        rows = np.array([self.pva(tk) for tk in t.tolist()], dtype=float).reshape(-1, 6)
        return tuple(rows[:, i] for i in range(6))

    def to_dict(self) -> dict:
        raise NotImplementedError


class _Analytic(Trajectory):
    """A trajectory whose ``pva`` is one formula, ``_pva(t, ops)``, over an arithmetic
    namespace: floats (``SCALAR``) or arrays of times (``ARRAY``), the same operations."""

    def _pva(self, t, ops):
        raise NotImplementedError

    def pva(self, t):
        return self._pva(t, SCALAR)

    def pva_array(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        if type(self).pva is not _Analytic.pva:   # a subclass with a pva of its own
            return super().pva_array(t)
        return tuple(np.broadcast_to(np.asarray(v, dtype=float), t.shape)
                     for v in self._pva(t, ARRAY))


@dataclass(frozen=True)
class Circle(_Analytic):
    """x_r = cx + R cos(w t + phase), y_r = cy + R sin(w t + phase) (E1-E3: R=10, w=0.1)."""

    radius: float = 10.0
    omega: float = 0.1
    cx: float = 0.0
    cy: float = 0.0
    phase: float = 0.0

    @property
    def scale(self) -> float:
        return self.radius

    def _pva(self, t, ops):
        R, w = self.radius, self.omega
        a = w * t + self.phase
        c, s = ops.cos(a), ops.sin(a)
        return (self.cx + R * c, self.cy + R * s, -R * w * s, R * w * c,
                -R * w * w * c, -R * w * w * s)

    def to_dict(self):
        return {"type": "circle", "radius": self.radius, "omega": self.omega,
                "cx": self.cx, "cy": self.cy, "phase": self.phase}


@dataclass(frozen=True)
class FigureEight(_Analytic):
    """x_r = ax sin(w t), y_r = y0 + ay sin(2 w t) (E4: ax=10, ay=5, y0=6.8, w=0.1)."""

    ax: float = 10.0
    ay: float = 5.0
    y0: float = 6.8
    omega: float = 0.1

    @property
    def scale(self) -> float:
        return max(self.ax, self.ay)

    def _pva(self, t, ops):
        w = self.omega
        s1, c1 = ops.sin(w * t), ops.cos(w * t)
        s2, c2 = ops.sin(2 * w * t), ops.cos(2 * w * t)
        return (self.ax * s1, self.y0 + self.ay * s2, self.ax * w * c1, 2 * self.ay * w * c2,
                -self.ax * w * w * s1, -4 * self.ay * w * w * s2)

    def to_dict(self):
        return {"type": "figure_eight", "ax": self.ax, "ay": self.ay, "y0": self.y0,
                "omega": self.omega}


@dataclass(frozen=True)
class Line(_Analytic):
    """Straight line from (x0, y0) along heading at constant speed."""

    x0: float = 0.0
    y0: float = 0.0
    heading_rad: float = 0.0
    speed: float = 1.0

    scale = 10.0

    def _pva(self, t, ops):
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)   # constants: math
        d = self.speed * t
        return (self.x0 + d * c, self.y0 + d * s, self.speed * c, self.speed * s, 0.0, 0.0)

    def to_dict(self):
        return {"type": "line", "x0": self.x0, "y0": self.y0, "heading_rad": self.heading_rad,
                "speed": self.speed}


class Waypoints(Trajectory):
    """A user's list of waypoints, smoothed by a C2 cubic spline through them.

    The spline is parametrised by chord length and traversed at ``speed`` along that
    parameter, so the speed is close to ``speed`` (exactly so on straight stretches). After the
    last waypoint the reference stops there.
    """

    def __init__(self, points, speed: float = 1.0):
        from scipy.interpolate import CubicSpline

        try:
            pts = np.asarray(points, dtype=float)
        except (TypeError, ValueError):  # ragged or non-numeric
            pts = np.empty((0,))
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"waypoints: expected a list of at least two [x, y], got {points!r}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("waypoints: every coordinate must be finite")
        seg = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(seg <= 0):
            raise ValueError("waypoints: consecutive points must differ")
        if not speed > 0:  # also rejects NaN
            raise ValueError(f"waypoints: speed must be positive, got {speed!r}")
        self.points = pts
        self.speed = float(speed)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(s[-1])
        self._sx = CubicSpline(s, pts[:, 0], bc_type="natural")
        self._sy = CubicSpline(s, pts[:, 1], bc_type="natural")
        span = pts.max(axis=0) - pts.min(axis=0)
        self.scale = float(max(span.max() / 2.0, 1.0))

    def pva(self, t):
        s = self.speed * t
        if s >= self.length:
            x, y = float(self._sx(self.length)), float(self._sy(self.length))
            return (x, y, 0.0, 0.0, 0.0, 0.0)
        v = self.speed
        return (float(self._sx(s)), float(self._sy(s)), float(self._sx(s, 1)) * v,
                float(self._sy(s, 1)) * v, float(self._sx(s, 2)) * v * v,
                float(self._sy(s, 2)) * v * v)

    def to_dict(self):
        return {"type": "waypoints", "points": self.points.tolist(), "speed": self.speed}


_TYPES = {"circle": Circle, "figure_eight": FigureEight, "line": Line}


def from_dict(d: dict, where: str = "trajectory") -> Trajectory:
    """Build a trajectory from its dict form (``{"type": "circle", ...}``).

    Every error names the offending field (``trajectory.radius: ...``).
    """
    if not isinstance(d, dict) or "type" not in d:
        raise ValueError(f"{where}: expected a table with a 'type' field, got {d!r}")
    kind = d["type"]
    if kind != "waypoints" and kind not in _TYPES:
        raise ValueError(
            f"{where}.type: expected one of {sorted([*_TYPES, 'waypoints'])!r}, got {kind!r}")
    fields = (("points", "speed") if kind == "waypoints"
              else tuple(f.name for f in dataclasses.fields(_TYPES[kind])))
    kw = {}
    for k, v in d.items():
        if k == "type":
            continue
        if k not in fields:
            raise ValueError(
                f"{where}.{k}: not a field of a {kind!r} trajectory (fields: {sorted(fields)!r})")
        if k == "points":
            kw[k] = v
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{where}.{k}: expected a finite number, got {v!r}")
        else:
            kw[k] = float(v)
    if kind != "waypoints":
        return _TYPES[kind](**kw)
    if "points" not in kw:
        raise ValueError(f"{where}.points: required for a waypoint trajectory")
    if not kw.get("speed", 1.0) > 0:
        raise ValueError(f"{where}.speed: expected a positive number, got {kw['speed']!r}")
    try:
        return Waypoints(**kw)
    except ValueError as exc:
        raise ValueError(f"{where}.points: {str(exc).removeprefix('waypoints: ')}") from exc


def _atan2(y, x):
    """atan2 over arrays with the bits of ``math.atan2`` (numpy's where it matches here)."""
    if numpy_matches_math("arctan2"):
        return np.arctan2(y, x)
    return np.array(list(map(math.atan2, y.tolist(), x.tolist())))


class BatchedReference:
    """x_r, y_r and the heading atan2(dy, dx) of every trajectory's ``pva(k * T)`` for
    k < n_steps: arrays ``x``, ``y``, ``heading`` of shape (n_steps, B); ``at(k)`` gives row k.
    The same bits as ``pva`` and ``math.atan2`` per step (``pva_array``)."""

    def __init__(self, trajectories, n_steps: int, T: float):
        trajectories = list(trajectories)
        self.n_steps = int(n_steps)
        self.T = T
        t = np.arange(self.n_steps) * T
        B = len(trajectories)
        self.x = np.empty((self.n_steps, B))
        self.y = np.empty((self.n_steps, B))
        self.heading = np.empty((self.n_steps, B))
        for j, tr in enumerate(trajectories):
            x, y, dx, dy, _, _ = tr.pva_array(t)
            self.x[:, j] = x
            self.y[:, j] = y
            self.heading[:, j] = _atan2(np.ascontiguousarray(dy), np.ascontiguousarray(dx))

    def at(self, k: int):
        return self.x[k], self.y[k], self.heading[k]
