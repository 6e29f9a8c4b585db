"""Tracking metrics of MODEL.md §6, computed on the true plant state.

Position error e_p(t) = ||(X, Y) - (x_r, y_r)||, heading error wrap(theta - theta_r) with
theta_r = atan2(y_r', x_r'); over the steady window: max and RMS of e_p, max |heading error|;
settling time: the first t after which e_p stays below 0.1 m (None if it never does).

One run and a batch share every function here: the errors are elementwise (a column of one run
or the (N, B) errors of ``hil.sim.batch.run_batch``), and :func:`error_metrics` reduces a
column, or each column of a batch with the same code, so a batched run reports the bits of the
single runs (``tests/test_batch.py``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SETTLE_THRESHOLD_M", "position_error", "heading_error", "position_error_xy",
           "heading_error_of", "steady_window", "settling_time", "error_metrics",
           "tracking_metrics", "estimate_summary", "ONSET_WINDOW_S", "fault_onsets",
           "torque_rate", "feasible_error_metrics", "feasible_run_metrics"]

SETTLE_THRESHOLD_M = 0.1


def position_error_xy(x, y, xr, yr):
    """||(x, y) - (xr, yr)|| elementwise (floats or arrays of any shape)."""
    return np.hypot(x - xr, y - yr)


def heading_error_of(theta, theta_r):
    """wrap(theta - theta_r) to [-pi, pi) elementwise (floats or arrays of any shape)."""
    return (theta - theta_r + np.pi) % (2 * np.pi) - np.pi


def position_error(state: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return position_error_xy(state[:, 0], state[:, 1], ref[:, 0], ref[:, 1])


def heading_error(state: np.ndarray, ref_heading: np.ndarray) -> np.ndarray:
    return heading_error_of(state[:, 2], ref_heading)


def steady_window(window: tuple[float, float], t_end: float) -> tuple[float, float]:
    """The scenario's steady window cut to the run; a run shorter than the window's start
    (a --duration override) is measured over its second half instead, and says so in
    ``window_s``."""
    if window[0] < t_end:
        return window[0], min(window[1], t_end)
    return 0.5 * t_end, t_end


def settling_time(t: np.ndarray, e: np.ndarray, threshold: float = SETTLE_THRESHOLD_M):
    above = np.nonzero(e >= threshold)[0]
    if len(above) == 0:
        return float(t[0])
    last = above[-1]
    if last == len(e) - 1:
        return None
    return float(t[last + 1])


def _column_metrics(t, e, eh, window) -> dict:
    m = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    if not np.any(m):
        raise ValueError(f"steady window {window!r} holds no samples (t in [{t[0]}, {t[-1]}])")
    return {
        "max_pos_err_ss_m": float(np.max(e[m])),
        "rms_pos_err_ss_m": float(np.sqrt(np.mean(e[m] ** 2))),
        "max_heading_err_ss_rad": float(np.max(np.abs(eh[m]))),
        "settling_time_s": settling_time(t, e),
        "max_pos_err_m": float(np.max(e)),
        "window_s": list(window),
    }


def error_metrics(t, e, eh, window):
    """The MODEL.md §6 metrics (and ``window_s``) from the position and heading errors.

    One run: ``e``, ``eh`` of shape (N,) and ``window`` a (lo, hi) -> a dict. A batch: shape
    (N, B) and ``window`` one (lo, hi) per column -> a list of B dicts, each column reduced as
    one run (so the same bits). Raises ``ValueError`` when a window holds no sample of ``t``.
    """
    e, eh = np.asarray(e), np.asarray(eh)
    if e.ndim == 1:
        return _column_metrics(t, e, eh, window)
    windows = list(window)
    if len(windows) != e.shape[1]:
        raise ValueError(f"error_metrics: {e.shape[1]} columns, {len(windows)} windows")
    return [_column_metrics(t, e[:, j], eh[:, j], w) for j, w in enumerate(windows)]


def tracking_metrics(t, state, ref, ref_heading, window) -> dict:
    """:func:`error_metrics` of a trace (true state against the reference), without
    ``window_s``."""
    out = error_metrics(t, position_error(state, ref), heading_error(state, ref_heading),
                        window)
    del out["window_s"]
    return out


def estimate_summary(res, ctrl) -> dict:
    """What a controller with estimates adds to the JSON: eta_hat_mean over 60-120 s (or the
    second half of a shorter run), the position estimation error over the steady window
    (``max_est_err_ss_m``, ``rms_est_err_ss_m``) and the fault flags with the time each was
    first raised."""
    est = res.trace.estimates
    out = {}
    if "eta_hat" in est:
        t = res.trace.t
        lo = 60.0 if t[-1] > 60.0 else 0.5 * t[-1]
        m = t >= lo
        out["eta_hat_mean"] = [float(v) for v in est["eta_hat"][m].mean(axis=0)]
    if "x_hat" in est and "window_s" in res.metrics:
        # the position estimate against the true plant position over the steady window
        # (MODEL.md §6 "estimator errors")
        t = res.trace.t
        lo, hi = res.metrics["window_s"]
        m = (t >= lo - 1e-9) & (t <= hi + 1e-9)
        e = position_error(est["x_hat"][m, :2], res.trace.state[m, :2])
        if e.size and np.all(np.isfinite(e)):
            out["max_est_err_ss_m"] = float(np.max(e))
            out["rms_est_err_ss_m"] = float(np.sqrt(np.mean(e ** 2)))
    if hasattr(ctrl, "flag_times"):
        out["fault_flags"] = dict(ctrl.flag_times)
    return out


#: A torque step within this many seconds after a fault starts (or ends) is the fault's onset
#: and is not counted by :func:`torque_rate` (docs/ftc.md §5, "Smooth torque").
ONSET_WINDOW_S = 0.5


def fault_onsets(faults) -> list[float]:
    """The times at which a ``FaultSchedule``'s faults start or end (sensor and actuator)."""
    times = set()
    for f in (*faults.sensor, *faults.actuator):
        times.add(float(f.start))
        if getattr(f, "end", None) is not None:
            times.add(float(f.end))
    return sorted(times)


def torque_rate(t, tau, onsets=(), window: float = ONSET_WINDOW_S) -> dict:
    """Mean and max |delta tau| per scan [N m] of a torque trace ``tau`` (N, 2) at times ``t``,
    over both motors, without the steps of the ``window`` seconds after each time in
    ``onsets`` (a fault's onset: ``fault_onsets``). ``n_steps``: the steps counted."""
    t = np.asarray(t, dtype=float)
    d = np.abs(np.diff(np.asarray(tau, dtype=float), axis=0))
    keep = np.ones(len(d), dtype=bool)
    for t0 in onsets:
        keep &= ~((t[1:] >= t0 - 1e-9) & (t[1:] < t0 + window - 1e-9))
    d = d[keep]
    if d.size == 0:
        return {"mean_dtau_Nm": 0.0, "max_dtau_Nm": 0.0, "n_steps": 0}
    return {"mean_dtau_Nm": float(np.mean(d)), "max_dtau_Nm": float(np.max(d)),
            "n_steps": int(len(d))}


def feasible_error_metrics(t, e, feasible, window) -> dict:
    """Max and RMS of the position error ``e`` over the samples of the steady ``window`` at
    which ``feasible`` (same shape as ``t``; ``hil.sim.feasibility.feasible_mask``) holds:
    the issue 19 targets of E3/E4 on the truth plant, "over their feasible parts".
    ``feasible_share``: the fraction of the window's samples counted (0: both None)."""
    t, e = np.asarray(t, dtype=float), np.asarray(e, dtype=float)
    w = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    m = w & np.asarray(feasible, dtype=bool)
    n = int(np.count_nonzero(m))
    share = n / max(1, int(np.count_nonzero(w)))
    if n == 0:
        return {"max_pos_err_feasible_m": None, "rms_pos_err_feasible_m": None,
                "feasible_share": share}
    return {"max_pos_err_feasible_m": float(np.max(e[m])),
            "rms_pos_err_feasible_m": float(np.sqrt(np.mean(e[m] ** 2))),
            "feasible_share": share}


def feasible_run_metrics(res, scenario) -> dict:
    """:func:`feasible_error_metrics` of a ``RunResult`` of ``scenario``, with the truth
    plant's feasibility of its reference (``hil.sim.feasibility``) over the run."""
    from hil.sim.feasibility import feasibility, feasible_mask  # lazy: scipy

    tr = res.trace
    t = tr.t
    rep = feasibility(scenario, duration=float(t[-1]))
    window = res.metrics.get("window_s") or steady_window(scenario.window, float(t[-1]))
    return feasible_error_metrics(t, position_error(tr.state, tr.ref), feasible_mask(t, rep),
                                  window)
