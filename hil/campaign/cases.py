"""Fault campaigns: many scenarios, checked against the controller's promises.

A *case* is one closed-loop run: a trajectory, an initial pose, a fault schedule, a seed, a
controller and a duration. :func:`evaluate` runs it with ``hil.sim.runner.run`` and returns a
:class:`Verdict`: the metrics and, per property, pass or fail (docs/campaigns.md):

=================  ===========================================================  ===========
property           claim                                                        envelopes
=================  ===========================================================  ===========
``no_raise``       the run completes                                            all
``finite``         no NaN / inf in the plant state or the torque commands       all
``torque_limits``  |tau_cmd| <= tau_max (40 N m)                                all
``eta_range``      eta_hat in [eta_min, 1] at every scan (controllers with it)  all
``no_saturation``  no overflow bit latched (fixed-point controllers)            assumption-2
``steady_error``   max position error over [10 s, end] <= STEADY_BOUND_M        assumption-2
``flagged``        every identifiable fault (``envelopes.IDENTIFIABLE``) with   stress
                   onset >= ARM_BY_S (5 s), not under a dropout or stuck value
                   on its channel (:func:`masked`), is flagged on its channel
                   within 1 s
=================  ===========================================================  ===========

Each case's verdict (:func:`case_verdict`) is ``pass`` (every checked property held and the
envelope bounds the tracking error), ``FAIL``, or ``unbounded`` ("unbounded by the envelope":
the checks held, but the envelope bounds no tracking error, so a stress case never reads as a
pass), with the faults no property bounds named; :func:`summarise` puts each property's
verdict next to the max e_p distribution of the cases it checked (docs/campaigns.md,
"Verdicts").

Random campaigns draw case ``i`` from its own generator ``default_rng([seed, i])``
(``hil.campaign.envelopes.sample_case``), and results are sorted by case index, so the summary does
not depend on the number of workers or on the executor (local processes or Dask).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from firmware_model.controllers import make_controller
from firmware_model.interface import CHANNELS
from firmware_model.params import DEFAULT
from hil.campaign.envelopes import (
    FLAG_WITHIN_S,
    IDENTIFIABLE,
    Envelope,
    channel_class,
    describe,
    get_envelope,
    identifiable,
    magnitude,
    magnitude_label,
    sample_case,
)
from hil.sim.faults import FaultSchedule
from hil.sim.runner import run
from hil.sim.scenarios import Scenario, get_scenario
from hil.sim.trajectories import Trajectory, from_dict

__all__ = ["Case", "Verdict", "PROPERTIES", "STEADY_BOUND_M", "STEADY_FROM_S", "ETA_MIN",
           "evaluate", "masked", "random_cases", "file_cases", "Collector", "summarise",
           "write_worst_cases", "plot_campaign", "CLAIMS", "PASS", "FAIL",
           "UNBOUNDED", "case_verdict", "unpromised_faults", "flag_promise", "bounds_tracking",
           "steady_window"]

#: Bound on the steady tracking error in the assumption-2 envelope [m] over
#: [STEADY_FROM_S, end] (measured worst over 2,000 discovery cases: see docs/campaigns.md).
STEADY_BOUND_M = 0.2
STEADY_FROM_S = 10.0
#: The efficiency observer's projection interval lower end (EfficiencyGains.eta_min).
ETA_MIN = 0.2
#: eta_min as the fixed-point program holds it is 0.2 rounded to its Q format
#: (0.19999998807907104 = 0.2 - 1.2e-8): the eta range is checked with this tolerance.
ETA_TOL = 2.0**-24
#: The residual tests must be armed by this time (the float FTC arms after 2.6-2.9 s from a
#: start within 0.5 m of the reference); identifiable faults from then on must be flagged.
ARM_BY_S = 5.0
PROPERTIES = ("no_raise", "finite", "torque_limits", "eta_range", "no_saturation",
              "steady_error", "flagged")
_ENVELOPE_PROPS = {
    "assumption-2": ("no_raise", "finite", "torque_limits", "eta_range", "no_saturation",
                     "steady_error"),
    "stress": ("no_raise", "finite", "torque_limits", "eta_range", "flagged"),
}
#: What each property claims, for reports (docs/campaigns.md, "Verdicts").
CLAIMS = {
    "no_raise": "run completes",
    "finite": "state, τ finite",
    "torque_limits": "|τ| ≤ τ_max",
    "eta_range": "η̂ in [η_min, 1]",
    "no_saturation": "no overflow",
    "steady_error": f"max e_p ≤ {STEADY_BOUND_M:g} m",
    "flagged": f"flag ≤ {FLAG_WITHIN_S:g} s",
}
#: A case's verdict: every property its envelope checks held and the envelope bounds its
#: tracking error (PASS); a checked property failed or the run raised (FAIL); every checked
#: property held, but the envelope bounds not the tracking error, so nothing promised what
#: its faults do to it (UNBOUNDED: "unbounded by the envelope", never counted as a pass).
PASS, FAIL, UNBOUNDED = "pass", "FAIL", "unbounded"


@dataclass(frozen=True)
class Case:
    """One run of a campaign (everything needed to replay it)."""

    index: int
    controller: str
    trajectory: dict
    initial_pose: tuple[float, float, float]
    faults: dict
    seed: int
    duration: float
    envelope: str = "stress"
    #: the simulated vehicle (``hil.sim.plants``: "paper" or "truth"); part of the case, so
    #: of its dict, its verdict and its replay command (``tmv-ftc campaign`` defaults to
    #: ``DEFAULT_PLANT``, the API to the design model, as ``hil.sim.runner.run``)
    plant: str = "paper"

    @property
    def schedule(self) -> FaultSchedule:
        return FaultSchedule.from_dict(self.faults)

    def scenario(self) -> Scenario:
        return make_scenario(from_dict(self.trajectory), self.initial_pose, self.schedule,
                             self.duration, name=f"case{self.index}")


def steady_window(duration: float) -> tuple[float, float]:
    """The window a case's tracking metrics are taken over: [STEADY_FROM_S, end], or the
    second half of a run shorter than 2 STEADY_FROM_S."""
    return (min(STEADY_FROM_S, 0.5 * float(duration)), float(duration))


def make_scenario(traj: Trajectory, pose, schedule: FaultSchedule, duration: float,
                  name: str = "case") -> Scenario:
    return Scenario(name, traj, tuple(float(v) for v in pose), schedule,
                    duration=float(duration), window=steady_window(duration))


@dataclass
class Verdict:
    case: Case
    properties: dict[str, bool | None]
    metrics: dict = field(default_factory=dict)
    error: str | None = None
    flag_times: dict = field(default_factory=dict)
    wall_time_s: float = 0.0

    def to_dict(self) -> dict:
        return {"case": asdict(self.case), "properties": self.properties,
                "metrics": self.metrics, "error": self.error, "flag_times": self.flag_times,
                **case_verdict(self)}


def bounds_tracking(envelope: str) -> bool:
    """Does the envelope bound the tracking error (``steady_error`` among its properties)?"""
    return "steady_error" in _ENVELOPE_PROPS.get(envelope, _ENVELOPE_PROPS["stress"])


def unpromised_faults(v: Verdict, T: float | None = None) -> list[str]:
    """The faults of a case whose effect no checked property bounds, each with the reason
    (empty when the envelope bounds the tracking error: that bound covers every fault).
    A sensor fault is covered when the ``flagged`` property checked it; an actuator loss is
    never covered (only η̂'s range is promised, not what the loss does to the tracking)."""
    if bounds_tracking(v.case.envelope):
        return []
    if T is None:
        T = DEFAULT.timing.controller_period
    case = v.case
    out = []
    scales = None
    for f in case.schedule.sensor:
        if "flagged" not in v.properties:
            why = "no flag promise in this envelope"
        else:
            if scales is None:
                scales = case.scenario().channel_scales()
            why = flag_promise(f, case, T, scales)
            if why is None and v.properties["flagged"] is None:
                why = "the controller reports no fault flags"
        if why is not None:
            out.append(f"{describe(f)} ({why})")
    out += [f"{describe(a)} (only η̂'s range is promised)" for a in case.schedule.actuator]
    return out


def case_verdict(v: Verdict) -> dict:
    """``{"verdict": PASS | FAIL | UNBOUNDED, "failed": [...], "unpromised": [...]}`` of one
    case (see PASS)."""
    failed = sorted(k for k, x in v.properties.items() if x is False)
    if v.error is not None or failed:
        verdict = FAIL
    elif bounds_tracking(v.case.envelope):
        verdict = PASS
    else:
        verdict = UNBOUNDED
    return {"verdict": verdict, "failed": failed,
            "unpromised": [] if verdict == FAIL else unpromised_faults(v)}


class _Probe:
    """Wraps a controller; records the status word (fixed-point) or the flags (float FTC)
    after each step, for the flag-latency property."""

    def __init__(self, inner):
        self.inner = inner
        self.status: list[int] = []

    def __getattr__(self, item):
        return getattr(self.inner, item)

    def reset(self):
        self.status = []
        self.inner.reset()

    def estimates(self):
        return self.inner.estimates()

    def step(self, meas, ref):
        u = self.inner.step(meas, ref)
        inner = self.inner
        if hasattr(inner, "exe") and "STATUS" in getattr(inner, "_outputs", {}):
            self.status.append(int(inner.exe.O[inner._outputs["STATUS"]]))
        elif hasattr(inner, "faulty"):
            s = 2 if getattr(inner, "armed", False) else 0
            for i, f in enumerate(inner.faulty):
                s |= (1 << (i + 2)) if f else 0
            self.status.append(s)
        return u


def masked(f, schedule: FaultSchedule) -> bool:
    """Is fault f hidden by a dropout or a stuck value on its own channel at some time of
    [onset, onset + FLAG_WITHIN_S]? A dropped channel has no sample to test, and a stuck one
    holds a value read before the fault acted (the injector applies stuck after scale and
    bias), so the sensors cannot show the fault then. (Found by the 1,000-case stress
    campaign: 6 of its 12 unflagged faults sat under a dropout or a stuck value.)"""
    t0, t1 = f.start, f.start + FLAG_WITHIN_S
    return any(g is not f and g.channel == f.channel and g.kind in ("dropout", "stuck")
               and g.start < t1 and (g.end is None or g.end > t0) for g in schedule.sensor)


def flag_promise(f, case: Case, T: float, scales=None) -> str | None:
    """Why the ``flagged`` property does not check sensor fault f of ``case`` (None: it does,
    f must be flagged on its channel within FLAG_WITHIN_S). ``scales`` (the scenario's
    channel scales) is computed when needed and not given."""
    sched = case.schedule
    if not identifiable(f):
        return ("not identifiable: consistent with the model"
                if (f.kind, channel_class(f.channel)) not in IDENTIFIABLE else
                "below the identifiable magnitude")
    if masked(f, sched):
        return "under a dropout or stuck value on its channel"
    if scales is None:
        scales = case.scenario().channel_scales()
    if not identifiable(f, sched, scales):
        return "under extra noise on its channel or a heavy actuator loss"
    end = f.end if f.end is not None else case.duration
    if f.start < ARM_BY_S:
        return f"onset before {ARM_BY_S:g} s (the tests arm)"
    if end - f.start < FLAG_WITHIN_S:
        return f"shorter than {FLAG_WITHIN_S:g} s"
    if f.start + FLAG_WITHIN_S > case.duration - T:
        return f"onset within {FLAG_WITHIN_S:g} s of the run's end"
    return None


def _flag_check(case: Case, status: np.ndarray, T: float) -> tuple[bool | None, dict]:
    """Every identifiable fault with onset after arming, lasting >= FLAG_WITHIN_S and ending
    before the run, and not masked (:func:`masked`), is flagged on its channel within
    FLAG_WITHIN_S of its onset (the faults :func:`flag_promise` says are promised)."""
    if len(status) == 0:
        return None, {}
    t = np.arange(len(status)) * T
    armed = (status & 2) != 0  # reported, not a condition: a controller that never arms fails
    times = {"armed": float(t[np.argmax(armed)]) if armed.any() else None}
    for i, ch in enumerate(CHANNELS):
        on = (status & (1 << (i + 2))) != 0
        if on.any():
            times[ch] = round(float(t[np.argmax(on)]), 6)
    checked = False
    ok = True
    scales = None
    for f in case.schedule.sensor:
        if identifiable(f) and not masked(f, case.schedule) and scales is None:
            scales = case.scenario().channel_scales()
        if flag_promise(f, case, T, scales) is not None:
            continue
        checked = True
        ft = times.get(f.channel)
        if ft is None or ft > f.start + FLAG_WITHIN_S + 1e-9:
            ok = False
    return (ok if checked else None), times


def evaluate(case: Case, controller=None) -> Verdict:
    """Run one case and check the properties of its envelope (others are None)."""
    t0 = time.perf_counter()
    props: dict[str, bool | None] = dict.fromkeys(PROPERTIES)
    wanted = _ENVELOPE_PROPS.get(case.envelope, _ENVELOPE_PROPS["stress"])
    ctrl = controller if controller is not None else make_controller(case.controller)
    probe = _Probe(ctrl)
    try:
        res = run(case.scenario(), probe, seed=case.seed, plant=case.plant)
    except Exception as exc:  # noqa: BLE001 - "nothing raises" is a property
        props["no_raise"] = False
        return Verdict(case, {k: v for k, v in props.items() if k in wanted},
                       error=f"{type(exc).__name__}: {exc}",
                       wall_time_s=time.perf_counter() - t0)
    tr = res.trace
    props["no_raise"] = True
    props["finite"] = bool(np.isfinite(tr.state).all() and np.isfinite(tr.tau_cmd).all())
    tau_max = ctrl.params.vehicle.tau_max
    props["torque_limits"] = bool(np.all(np.abs(tr.tau_cmd) <= tau_max + 1e-9))
    est = tr.estimates
    eta = None
    if "eta_hat" in est:
        eta = np.asarray(est["eta_hat"])
    elif "eta_hat_0" in est:
        eta = np.stack([est["eta_hat_0"], est["eta_hat_1"]], axis=1)
    if eta is not None:
        props["eta_range"] = bool(np.all((eta >= ETA_MIN - ETA_TOL) & (eta <= 1.0 + ETA_TOL)))
    sats = ctrl.saturations() if hasattr(ctrl, "saturations") else None
    if sats is not None:
        props["no_saturation"] = not sats
    props["steady_error"] = bool(res.metrics["max_pos_err_ss_m"] <= STEADY_BOUND_M)
    T = ctrl.params.timing.controller_period
    props["flagged"], times = _flag_check(case, np.asarray(probe.status, dtype=np.int64), T)
    metrics = {k: v for k, v in res.metrics.items() if k != "window_s"}
    if sats:
        metrics["saturations"] = sats
    return Verdict(case, {k: v for k, v in props.items() if k in wanted}, metrics,
                   flag_times=times, wall_time_s=time.perf_counter() - t0)


# -- building campaigns -----------------------------------------------------------------------
def random_cases(n: int, seed: int, envelope: str | Envelope, controllers,
                 duration: float | None = None, plant: str = "paper") -> list[Case]:
    """n random cases per controller (the same n scenarios for every controller), on
    ``plant``."""
    env = get_envelope(envelope)
    dur = env.duration if duration is None else float(duration)
    cases = []
    for i in range(n):
        traj, pose, sched, run_seed = sample_case(seed, i, env)
        for c in controllers:
            cases.append(Case(len(cases), c, traj.to_dict(), pose, sched.to_dict(), run_seed,
                              dur, env.name, plant))
    return cases


def file_cases(path, seed: int, controllers, envelope: str = "stress",
               scenario: str = "E1", duration: float | None = None,
               plant: str = "paper") -> list[Case]:
    """The schedule of a fault file on a named scenario, one case per controller."""
    sc = get_scenario(scenario)
    sched = FaultSchedule.load(path)
    dur = sc.duration if duration is None else float(duration)
    return [Case(k, c, sc.trajectory.to_dict(), sc.initial_pose, sched.to_dict(), seed, dur,
                 envelope, plant) for k, c in enumerate(controllers)]


class Collector:
    """Verdicts as they come in, with ``progress(done, total)`` after each part."""

    def __init__(self, total: int, progress=None):
        self.results: list[Verdict] = []
        self.done = 0
        self.total = total
        self.progress = progress

    def tick(self, part: list[Verdict]) -> None:
        self.results.extend(part)
        self.done += len(part)
        if self.progress is not None:
            self.progress(self.done, self.total)

    def sorted(self) -> list[Verdict]:
        self.results.sort(key=lambda v: v.case.index)
        return self.results



# -- summaries --------------------------------------------------------------------------------
def _worst_key(v: Verdict) -> float:
    if v.error is not None or not v.properties.get("finite", True):
        return math.inf
    return float(v.metrics.get("max_pos_err_ss_m", math.inf))


def _distribution(e: np.ndarray) -> dict:
    """p50 / p90 / p95 / max of the finite values of e (None when there are none)."""
    ok = e[np.isfinite(e)]
    if not len(ok):
        return {"n": 0, "p50": None, "p90": None, "p95": None, "max": None}
    return {"n": int(len(ok)), "p50": float(np.percentile(ok, 50)),
            "p90": float(np.percentile(ok, 90)), "p95": float(np.percentile(ok, 95)),
            "max": float(ok.max())}


def summarise(verdicts: list[Verdict], worst: int = 5) -> dict:
    """Per property its verdict next to the tracking-error distribution of the cases it
    covers; per case a verdict (PASS, FAIL or UNBOUNDED, :func:`case_verdict`) counted per
    controller beside the distribution of its max e_p; the worst cases with the faults no
    property bounds. Deterministic: no wall times in it.

    A property the envelope does not promise is left out, except ``steady_error``: where no
    envelope of the campaign bounds the tracking error it is listed with the verdict
    UNBOUNDED over every case, so that a campaign whose checks all held never reads as a
    tracking result."""
    cv = [case_verdict(v) for v in verdicts]
    err = np.array([v.metrics.get("max_pos_err_ss_m", np.nan) for v in verdicts], dtype=float)
    durations = sorted({v.case.duration for v in verdicts})
    window = list(steady_window(durations[0])) if len(durations) == 1 else None
    bounded = bool(verdicts) and all(bounds_tracking(v.case.envelope) for v in verdicts)
    props = {}
    for p in PROPERTIES:
        idx = [i for i, v in enumerate(verdicts) if v.properties.get(p) is not None]
        promised = any(p in _ENVELOPE_PROPS.get(v.case.envelope, _ENVELOPE_PROPS["stress"])
                       for v in verdicts)
        if idx:
            vals = [bool(verdicts[i].properties[p]) for i in idx]
            d = {"checked": len(vals), "passed": int(sum(vals)),
                 "rate": round(sum(vals) / len(vals), 6),
                 "verdict": PASS if all(vals) else FAIL}
        elif p == "steady_error" and not promised:
            idx = list(range(len(verdicts)))
            d = {"checked": 0, "passed": 0, "rate": None, "verdict": UNBOUNDED}
        elif promised:
            d = {"checked": 0, "passed": 0, "rate": None, "verdict": "not checked"}
        else:
            continue
        d["claim"] = CLAIMS[p]
        d["max_err_m"] = _distribution(err[idx])
        props[p] = d
    ctrl = {}
    for name in sorted({v.case.controller for v in verdicts}):
        idx = [i for i, v in enumerate(verdicts) if v.case.controller == name]
        dist = _distribution(err[idx])
        ctrl[name] = {
            "cases": len(idx),
            "errors": sum(verdicts[i].error is not None for i in idx),
            "pass": sum(cv[i]["verdict"] == PASS for i in idx),
            "unbounded": sum(cv[i]["verdict"] == UNBOUNDED for i in idx),
            "fail": sum(cv[i]["verdict"] == FAIL for i in idx),
            "max_err_p50_m": dist["p50"], "max_err_p90_m": dist["p90"],
            "max_err_p95_m": dist["p95"], "max_err_max_m": dist["max"],
            "max_err_median_m": dist["p50"],
        }
    order = sorted(range(len(verdicts)),
                   key=lambda i: (-_worst_key(verdicts[i]), verdicts[i].case.index))
    worst_cases = []
    for i in order[:worst]:
        v = verdicts[i]
        worst_cases.append({"index": v.case.index, "controller": v.case.controller,
                            "seed": v.case.seed,
                            "max_pos_err_ss_m": v.metrics.get("max_pos_err_ss_m"),
                            "verdict": cv[i]["verdict"], "failed": cv[i]["failed"],
                            "unpromised": cv[i]["unpromised"],
                            "error": v.error, "faults": v.case.faults})
    counts = {k: sum(c["verdict"] == k for c in cv) for k in (PASS, UNBOUNDED, FAIL)}
    return {"cases": len(verdicts), "verdicts": counts,
            "tracking": {"window_s": window, "bounded": bounded,
                         "bound_m": STEADY_BOUND_M if bounded else None,
                         **_distribution(err)},
            "properties": props, "controllers": ctrl, "worst": worst_cases}


def write_worst_cases(verdicts: list[Verdict], out: str | Path, worst: int = 5) -> list[dict]:
    """For each worst case: ``worst_<k>_faults.toml`` (a fault file) and
    ``worst_<k>_scenario.toml`` (trajectory, pose, window, duration, faults file) so that
    ``tmv-ftc simulate --scenario worst_<k>_scenario.toml --faults worst_<k>_faults.toml
    --controller C --seed S`` replays the case exactly. Returns what was written."""
    import tomli_w

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    order = sorted(verdicts, key=lambda v: (-_worst_key(v), v.case.index))[:worst]
    written = []
    for k, v in enumerate(order, 1):
        c = v.case
        ff = out / f"worst_{k}_faults.toml"
        sf = out / f"worst_{k}_scenario.toml"
        c.schedule.dump(ff)
        sc = c.scenario()
        sf.write_text(tomli_w.dumps({
            "name": f"campaign case {c.index}", "duration": c.duration,
            "initial_pose": list(c.initial_pose), "window": list(sc.window),
            "description": f"{c.envelope} case {c.index}, controller {c.controller}",
            "trajectory": c.trajectory, "faults": {"file": ff.name}}))
        cmd = (f"tmv-ftc simulate --scenario {sf} --faults {ff} --controller {c.controller} "
               f"--seed {c.seed} --plant {c.plant} --json")
        written.append({"rank": k, "index": c.index, "controller": c.controller,
                        "seed": c.seed, "faults": str(ff), "scenario": str(sf),
                        "replay": cmd, "max_pos_err_ss_m": v.metrics.get("max_pos_err_ss_m")})
    return written


_VERDICT_COLORS = {PASS: "tab:green", UNBOUNDED: "tab:orange", FAIL: "tab:red"}
_MARKERS = "os^Dvx+*"


def _window_text(verdicts: list[Verdict]) -> str:
    ds = sorted({v.case.duration for v in verdicts})
    if len(ds) == 1:
        lo, hi = steady_window(ds[0])
        return f"{lo:g}-{hi:g} s"
    return f"{STEADY_FROM_S:g} s-end"


# long function: one figure, its panels drawn in order, each a few lines
def plot_campaign(verdicts: list[Verdict], out: str | Path, label: str | None = None
                  ) -> list[str]:
    """max error distribution per controller; error against fault magnitude, one panel per
    fault kind (per channel class where the unit depends on it: bias, drift, spike), each
    point coloured by its case's verdict. ``label`` (e.g. ``--random 10 --seed 0``) goes into
    the titles with the envelope and the controllers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import NullFormatter

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    names = sorted({v.case.controller for v in verdicts})
    envs = ", ".join(sorted({v.case.envelope for v in verdicts}))
    head = (f"{len(verdicts)} cases, envelope {envs}" + (f", {label}" if label else "")
            + f"; {', '.join(names)}")
    win = _window_text(verdicts)
    ylabel = f"max e_p [m], {win}"
    verdict_of = {id(v): case_verdict(v)["verdict"] for v in verdicts}
    legend = [Line2D([], [], ls="", marker="o", color=c, label=k)
              for k, c in _VERDICT_COLORS.items()
              if any(x == k for x in verdict_of.values())]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    data = [[v.metrics["max_pos_err_ss_m"] for v in verdicts
             if v.case.controller == n and "max_pos_err_ss_m" in v.metrics] for n in names]
    ax.boxplot(data, showfliers=False)
    rng = np.random.default_rng(0)   # jitter only: the points are the cases
    for j, n in enumerate(names, 1):
        vs = [v for v in verdicts if v.case.controller == n and "max_pos_err_ss_m" in v.metrics]
        ax.scatter(j + rng.uniform(-0.12, 0.12, len(vs)),
                   [v.metrics["max_pos_err_ss_m"] for v in vs], s=10, zorder=3,
                   c=[_VERDICT_COLORS[verdict_of[id(v)]] for v in vs])
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    if any(bounds_tracking(v.case.envelope) for v in verdicts):
        ax.axhline(STEADY_BOUND_M, color="k", ls="--", lw=0.8)
    ax.set_title(f"max position error per controller\n{head}", fontsize=9)
    ax.legend(handles=legend, fontsize=7, title="case verdict", title_fontsize=7)
    fig.tight_layout()
    p = out / "max_error_per_controller.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    files.append(str(p))
    panels: dict[tuple[str, str | None], list[tuple[float, float, str, str]]] = {}
    for v in verdicts:
        if "max_pos_err_ss_m" not in v.metrics:
            continue
        e, c, vd = v.metrics["max_pos_err_ss_m"], v.case.controller, verdict_of[id(v)]
        for f in v.case.schedule.sensor:
            cls = channel_class(f.channel) if f.kind in ("bias", "drift", "spike") else None
            panels.setdefault((f.kind, cls), []).append(
                (magnitude(f, v.case.duration), e, c, vd))
        for f in v.case.schedule.actuator:
            panels.setdefault(("actuator", None), []).append((magnitude(f), e, c, vd))
    if panels:
        ks = sorted(panels, key=lambda k: (k[0], k[1] or ""))
        cols = min(4, len(ks))
        rows = math.ceil(len(ks) / cols)
        fig, axs = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows + 0.7),
                                squeeze=False, sharey=True)
        cls_names = {"pos": "x, y", "theta": "θ", "wheel": "ω_L, ω_R"}
        for a, k in zip(axs.flat, ks):
            for m, n in zip(_MARKERS, names):
                pts = [(mg, e, vd) for mg, e, c, vd in panels[k] if c == n and math.isfinite(mg)]
                if pts:
                    a.scatter([q[0] for q in pts], [q[1] for q in pts], s=12, marker=m,
                              c=[_VERDICT_COLORS[q[2]] for q in pts])
            kind, cls = k
            a.set_title(kind + (f" on {cls_names[cls]}" if cls else ""), fontsize=9)
            a.set_yscale("log")
            a.yaxis.set_minor_formatter(NullFormatter())
            a.set_xlabel(magnitude_label(kind, cls), fontsize=8)
            a.tick_params(labelsize=7)
            a.grid(True, alpha=0.3)
        for a in axs[:, 0]:
            a.set_ylabel(ylabel, fontsize=8)
        for a in axs.flat:
            a.tick_params(labelleft=True)
        for a in list(axs.flat)[len(ks):]:
            a.axis("off")
        handles = list(legend)
        if len(names) > 1:
            handles += [Line2D([], [], ls="", marker=m, color="grey", label=n)
                        for m, n in zip(_MARKERS, names)]
        fig.legend(handles=handles, fontsize=7, loc="upper left", ncol=len(handles),
                   title="case verdict", title_fontsize=7)
        fig.suptitle(f"max position error against fault magnitude: {head}\n"
                     "stuck and dropout: their duration (open-ended: to the run's end); "
                     "noise: its level as a fraction of the channel's scale", fontsize=9)
        fig.tight_layout()
        p = out / "error_vs_magnitude.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        files.append(str(p))
    return files
