"""Figures in the style of the paper's figures 4 and 7: x-y trajectory against the reference,
position error and heading error over time, one line per controller (``plot_tracking``); the
estimates of a run (``plot_estimates``); a HIL run with its faults and the controller's mode
(``plot_hil``, ``write_outputs``); the demo's η̂ and S7-1200 budget figures (``plot_eta_hat``,
``plot_budget``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_model.params import DEFAULT
from hil.can.logs import write_metrics
from hil.can.nodes import Mode
from hil.sim.metrics import heading_error, position_error

__all__ = ["plot_tracking", "plot_hil", "write_outputs", "plot_eta_hat", "plot_budget"]

COLORS = {"ftc": "tab:red", "ftc-fixed": "tab:orange", "ekf": "tab:purple",
          "pid": "tab:blue", "smc": "tab:green"}


def run_label(results, title: str | None = None) -> str:
    """A figure title that always names the controllers and the seed: ``title`` (default
    "scenario E3"), then "ftc-fixed, pid; seed 0" (one seed per controller when they
    differ)."""
    if not isinstance(results, (list, tuple)):
        results = [results]
    seeds = sorted({getattr(r, "seed", None) for r in results} - {None})
    who = ", ".join(r.controller for r in results)
    if len(seeds) == 1:
        who += f"; seed {seeds[0]}"
    elif seeds:
        who = ", ".join(f"{r.controller} (seed {r.seed})" for r in results)
    return f"{title or f'scenario {results[0].scenario}'}\n{who}"


def plot_tracking(results, path: str | Path, title: str | None = None) -> Path:
    """Save a three-panel figure (trajectory, position error, heading error) for run results.

    ``results`` is one RunResult or a list of them (same scenario, different controllers).
    The title names the controllers and the seed (:func:`run_label`); the heading error is in
    degrees, as in every table for people (the JSON keys stay in radians, ``*_rad``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not isinstance(results, (list, tuple)):
        results = [results]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax_xy, ax_e, ax_h = axes
    ref = results[0].trace.ref
    ax_xy.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference")
    for r in results:
        tr = r.trace
        c = COLORS.get(r.controller)
        ax_xy.plot(tr.state[:, 0], tr.state[:, 1], color=c, lw=1.0, label=r.controller)
        ax_e.plot(tr.t, position_error(tr.state, tr.ref), color=c, lw=0.9, label=r.controller)
        ax_h.plot(tr.t, np.degrees(heading_error(tr.state, tr.ref_heading)), color=c, lw=0.9,
                  label=r.controller)
    ax_xy.plot(*results[0].trace.state[0, :2], "ko", ms=4, label="start")
    ax_xy.set(xlabel="X [m]", ylabel="Y [m]", title="(a) trajectory")
    ax_xy.axis("equal")
    ax_e.set(xlabel="t [s]", ylabel="position error [m]", title="(b) pose tracking error",
             yscale="log")
    ax_e.axhline(0.1, color="grey", lw=0.8, ls=":")
    ax_h.set(xlabel="t [s]", ylabel="heading error [deg]", title="(c) heading error")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(run_label(results, title))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_estimates(result, path: str | Path, params=None) -> Path:
    """The paper's figures 4d-f, 5 and 8 for a controller that exposes its estimates:
    differentiator outputs against the reference's true rates, the lateral force and the track
    slip seen by the estimator against the plant's truth, and eta_hat against eta."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    params = params or DEFAULT
    veh = params.vehicle
    tr = result.trace
    est = tr.estimates
    t = tr.t
    fig, ax = plt.subplots(2, 3, figsize=(15, 7.5))
    # (a, b) differentiator on the reference: rates against the analytic ones
    if "ref_diff" in est:
        rd = est["ref_diff"]
        true_rate = np.gradient(tr.ref, t, axis=0)
        for j, name in enumerate(("x", "y")):
            a = ax[0, j]
            a.plot(t, true_rate[:, j], "k--", lw=1, label=f"d{name}_r/dt (reference)")
            a.plot(t, rd[:, 2 + j], color="tab:red", lw=0.9, label="differentiator")
            a.set(xlabel="t [s]", ylabel="[m/s]", title=f"({'ab'[j]}) differentiator, {name} "
                  "channel", xlim=(0, 5))
            a.legend(fontsize=8)
    # (c) lateral force: M v_x omega from the estimate and from the truth
    a = ax[0, 2]
    xh = est.get("x_hat")
    if xh is not None:
        a.plot(t, veh.M * tr.state[:, 3] * tr.state[:, 5], "k--", lw=1, label="plant M v_x ω")
        a.plot(t, veh.M * xh[:, 3] * xh[:, 5], color="tab:red", lw=0.8, label="estimate")
        a.set(xlabel="t [s]", ylabel="[N]", title="(c) lateral (centripetal) force", ylim=(-40, 60))
        a.legend(fontsize=8)
    # (d, e) slip: plant truth against f_w / (C_w x_hat + f_w)
    if "f_w" in est and xh is not None:
        hB, r = veh.half_B, veh.r
        wheel = np.column_stack([(xh[:, 3] - hB * xh[:, 5]) / r, (xh[:, 3] + hB * xh[:, 5]) / r])
        meas = wheel + est["f_w"]
        with np.errstate(divide="ignore", invalid="ignore"):
            slip_hat = np.where(np.abs(meas) > 1.0, est["f_w"] / meas, np.nan)
        for j, side in enumerate(("left", "right")):
            a = ax[1, j]
            a.plot(t, tr.slip[:, j], "k--", lw=1, label="plant slip")
            a.plot(t, slip_hat[:, j], color="tab:red", lw=0.8, label="estimate")
            a.set(xlabel="t [s]", ylabel="slip [-]", title=f"({'de'[j]}) {side} track slip",
                  ylim=(-0.05, 0.08))
            a.legend(fontsize=8)
    # (f) efficiency
    a = ax[1, 2]
    if "eta_hat" in est:
        for j, (side, c) in enumerate((("left", "tab:blue"), ("right", "tab:red"))):
            a.plot(t, tr.eta[:, j], "--", color=c, lw=1, label=f"η {side} (plant)")
            a.plot(t, est["eta_hat"][:, j], color=c, lw=0.9, label=f"η̂ {side}")
        a.set(xlabel="t [s]", ylabel="efficiency [-]", title="(f) actuator efficiency",
              ylim=(0, 1.1))
        a.legend(fontsize=8)
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    fig.suptitle(run_label(result, f"{result.scenario}: estimates of {result.controller}"))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _intervals(t, mask, dt):
    """(start, end) spans where ``mask`` is true; a sample stands for [t_k, t_k + dt)."""
    out = []
    idx = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    for a, b in zip(idx[::2], idx[1::2]):
        out.append((float(t[a]), float(t[b - 1] + dt)))
    return out


#: the fault bands' colours: neither gold (HOLD) nor red (safe state)
FAULT_PALETTE = ("tab:blue", "tab:green", "tab:purple", "tab:cyan", "tab:brown", "tab:pink",
                 "tab:olive", "navy")


def plot_hil(result, path: str | Path) -> Path:
    """The figure of a HIL run (``tmv-ftc hil --log x.asc`` writes it as ``x.png``): the
    trajectory, the position and heading errors and the controller's mode over time, with
    the fault intervals (bus faults, and the scenario's sensor/actuator faults that do not
    last the whole run) and the HOLD and safe-state intervals shaded, a legend for each, and
    the scenario, controller and seed in the title. ``result`` is a ``HilResult``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = result.run.trace
    t = tr.t
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.01
    t_end = float(t[-1] + dt)
    modes = result.modes
    if modes is None:
        modes = np.full(len(t), Mode.RUN, dtype=np.int8)
    safe = _intervals(t, modes >= Mode.SAFE_STOP, dt)
    hold = _intervals(t, modes == Mode.HOLD, dt)
    faults, whole = _hil_faults(result, t, t_end)

    fig, axes = plt.subplots(2, 2, figsize=(14, 8.2))
    _hil_panels(axes.flat, result.run, modes, safe)
    labels = _hil_shading(axes.flat[1:], t, t_end, hold, safe, faults)
    _hil_legend_and_title(fig, result, labels, hold, whole)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _hil_faults(result, t, t_end: float) -> tuple[list, list]:
    """The fault intervals ``(label, start, end)`` of a HIL run (its bus faults, and the
    scenario's sensor/actuator faults that do not last the whole run), and the names of the
    faults that do."""
    faults, whole = [], []
    for f in result.faults:
        what = f.kind if f.kind in ("babble", "bus_off") else f"{f.kind} {f.message}"
        faults.append((f"bus: {what}", f.start, f.end if f.end is not None else t_end))
    sched = getattr(result, "scenario_faults", None)
    if sched is not None:
        for f in (*sched.sensor, *sched.actuator):
            name = f"{f.kind} {f.channel}" if hasattr(f, "channel") else f"eta_{f.side[0]} " \
                f"{f.eta:g}"
            if f.start <= t[0] + 1e-9 and (f.end is None or f.end >= t_end):
                whole.append(name)
            else:
                faults.append((f"scenario: {name}", f.start, f.end or t_end))
    return faults, whole


def _hil_panels(axes, run, modes, safe) -> None:
    """plot_hil's four panels: (a) trajectory with its safe stops, (b) position error,
    (c) heading error, (d) controller mode."""
    ax_xy, ax_e, ax_h, ax_m = axes
    tr = run.trace
    t = tr.t
    c = COLORS.get(run.controller, "tab:red")
    ax_xy.plot(tr.ref[:, 0], tr.ref[:, 1], "k--", lw=1.2, label="reference")
    ax_xy.plot(tr.state[:, 0], tr.state[:, 1], color=c, lw=1.0, label=run.controller)
    ax_xy.plot(*tr.state[0, :2], "ko", ms=4, label="start")
    for a, _ in safe:
        k = int(np.searchsorted(t, a))
        ax_xy.plot(*tr.state[k, :2], "X", color="tab:red", ms=9)
    ax_xy.set(xlabel="X [m]", ylabel="Y [m]", title="(a) trajectory (X: safe stop)")
    ax_xy.axis("equal")
    ax_xy.legend(fontsize=8)
    ax_e.plot(t, np.maximum(position_error(tr.state, tr.ref), 1e-4), color=c, lw=0.9)
    ax_e.set(xlabel="t [s]", ylabel="position error [m]", title="(b) pose tracking error",
             yscale="log")
    ax_e.axhline(0.1, color="grey", lw=0.8, ls=":")
    ax_h.plot(t, np.degrees(heading_error(tr.state, tr.ref_heading)), color=c, lw=0.9)
    ax_h.set(xlabel="t [s]", ylabel="heading error [deg]", title="(c) heading error")
    ax_m.step(t, modes, where="post", color="k", lw=1.0)
    ax_m.set(xlabel="t [s]", ylabel="controller mode", title="(d) controller mode",
             yticks=range(len(Mode.NAMES)), yticklabels=Mode.NAMES, ylim=(-0.5, 4.5))


def _hil_shading(time_axes, t, t_end: float, hold, safe, faults) -> dict:
    """Shade the HOLD and safe-state intervals over the whole height of each time axis, and
    the faults as a band along its top (never hidden by that shading), with an edge so that
    a 50 ms fault is still visible over a long run; returns fault label -> colour."""
    labels = {}
    for ax in time_axes:
        for a, b in hold:
            ax.axvspan(a, b, color="gold", alpha=0.45, lw=0)
        for a, b in safe:
            ax.axvspan(a, b, color="tab:red", alpha=0.18, lw=0)
        for name, a, b in faults:
            col = labels.setdefault(name, FAULT_PALETTE[len(labels) % len(FAULT_PALETTE)])
            ax.axvspan(a, b, ymin=0.9, ymax=1.0, facecolor=col, edgecolor=col, lw=1.5,
                       alpha=0.8)
            ax.axvline(a, color=col, lw=0.8, ls="--", alpha=0.8)
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t_end)
    return labels


def _hil_legend_and_title(fig, result, labels: dict, hold, whole) -> None:
    """plot_hil's legend (a patch per fault, HOLD, safe state) and its title (scenario,
    controller, seed, how the run ended; the faults that last the whole run)."""
    from matplotlib.patches import Patch

    b = result.bus
    handles = [Patch(color=col, alpha=0.8, label=f"fault (top band), {name}")
               for name, col in labels.items()]
    handles.append(Patch(color="gold", alpha=0.6, label=f"HOLD ({len(hold)} intervals, "
                         f"{b.get('time_in_hold_s', 0.0):g} s)"))
    handles.append(Patch(color="tab:red", alpha=0.3, label="safe state (SAFE_STOP/"
                         f"SAFE_STOPPED, {b.get('time_in_safe_state_s', 0.0):g} s)"))
    fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=8,
               frameon=False)
    run = result.run
    title = (f"HIL {run.scenario}: controller {run.controller}, seed {run.seed}; ended "
             f"{b.get('controller_mode', '?')}, safe-state entries "
             f"{b.get('safe_state_entries', 0)}, frames dropped {b.get('frames_dropped', 0)}")
    if whole:
        title += "\nwhole run: " + ", ".join(whole)
    fig.suptitle(title)


def write_outputs(result, log_path: str | Path) -> dict:
    """Beside a log ``run.asc``: ``run.metrics.json`` and ``run.png`` (``plot_hil``: the
    errors and the mode over time, the fault, HOLD and
    safe-state intervals shaded)."""
    base = Path(log_path)
    stem = base.with_suffix("")
    metrics = write_metrics(stem.with_name(stem.name + ".metrics.json"), result.summary())
    png = plot_hil(result, stem.with_name(stem.name + ".png"))
    return {"log": str(base), "metrics": str(metrics), "plot": str(png)}


def plot_eta_hat(run, path: str | Path, window_start: float) -> Path:
    """The actuator efficiency η̂ a controller estimated (``trace.estimates``) against the
    plant's true η, per side, with the window its mean is taken over shaded
    (``window_start`` to the end: ``hil.report.demo_steps.eta_window``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = run.trace
    est = tr.estimates
    fig, ax = plt.subplots(figsize=(10, 3.8))
    for j, (side, col) in enumerate((("left", "tab:blue"), ("right", "tab:red"))):
        ax.plot(tr.t, tr.eta[:, j], "--", color=col, lw=1, label=f"η {side} (plant)")
        if f"eta_hat_{j}" in est:
            ax.plot(tr.t, est[f"eta_hat_{j}"], color=col, lw=0.9, label=f"η̂ {side} (PLC)")
    lo = window_start
    ax.axvspan(lo, float(tr.t[-1]), color="grey", alpha=0.12, lw=0,
               label=f"η̂ mean window {lo:g}-{float(tr.t[-1]):g} s")
    ax.set(xlabel="t [s]", ylabel="efficiency [-]", ylim=(0, 1.15),
           title=f"{run.scenario}: actuator efficiency estimated by {run.controller} over CAN, "
                 f"seed {run.seed}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=5, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_budget(budget: dict, path: str | Path) -> Path:
    """The program's scan time as one stacked bar, a segment per block, against the limit
    for the whole program (the limit applies to the total, not to a block); the REAL profile
    build's total below it when known."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # a multi-rate program: the worst scan of its frame, the blocks that run on it
    # (docs/firmware.md, "The multi-rate program": share_of_period is that scan's share)
    worst = (budget.get("worst_tick") or {}).get("tick", 0)
    blocks = [b for b in budget["blocks"]
              if worst % b.get("period_scans", 1) == b.get("phase", 0)]
    limit = 100 * budget["max_share"]
    total = 100 * budget["share_of_period"]
    real = budget.get("real_share_of_period")
    fig, ax = plt.subplots(figsize=(10, 3.2 + 0.12 * len(blocks)))
    bar = f"{budget.get('target_name', 'S7-1200')} (DINT)"
    left = 0.0
    cmap = plt.get_cmap("tab20")
    for i, blk in enumerate(blocks):
        w = 100 * blk["share_of_period"]
        ax.barh([bar], [w], left=left, color=cmap(i % 20), edgecolor="white", lw=0.6,
                label=f"{blk['name']}: {w:.1f} %")
        if w >= 4.0:
            ax.text(left + w / 2, 0, blk["name"], ha="center", va="center", fontsize=7,
                    rotation=90 if w < 9 else 0)
        left += w
    ax.text(max(left, limit) + 0.8, 0, f"total {total:.1f} %", va="center", fontsize=9,
            fontweight="bold")
    if real is not None:
        ax.barh(["REAL profile build"], [100 * real], color="tab:grey", label=None)
        ax.text(max(100 * real, limit) + 0.8, 1, f"total {100 * real:.1f} %", va="center",
                fontsize=9, fontweight="bold")
    ax.axvline(limit, color="k", ls="--", lw=1.2)
    ax.text(limit, 1.0, f"limit {limit:.0f} %", va="bottom", ha="center", fontsize=8,
            transform=ax.get_xaxis_transform())
    ax.set_xlim(0, max(100.0, 1.08 * max(left, 100 * (real or 0))))
    ax.invert_yaxis()
    ax.set(xlabel=f"share of the {budget['period_ms']:g} ms scan period [%]")
    ax.set_title(f"S7-1200 scan time of the program: {total:.1f} % of {budget['period_ms']:g} ms "
                 f"({'within' if total <= limit else 'over'} the {limit:.0f} % limit); "
                 + (f"worst scan {worst} of the {budget['hyperperiod_scans']}-scan frame, "
                    if budget.get("hyperperiod_scans", 1) > 1 else "")
                 + "one segment per block", fontsize=10, pad=18)
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False,
              ncol=1 if len(blocks) <= 12 else 2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
