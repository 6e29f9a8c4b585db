"""The observer's one-step discretisation (reference/observers.py, MODEL.md §7).

One explicit Euler step per 10 ms scan is unstable near standstill (the friction slope makes
the closed observer stiff); dividing the velocity rows' increments by 1 + h D, D the friction
part of their diagonal (``lpv.friction_stiffness``), keeps the linearised one-step map inside
the unit circle wherever the continuous observer is stable.
"""

import numpy as np
import pytest

from firmware_model import lpv
from firmware_model.gains import load_gains
from firmware_model.params import DEFAULT
from firmware_model.reference.observers import ObserverGains
from firmware_model.synthesis_h2 import augmented_model

VEH = DEFAULT.vehicle
H = DEFAULT.timing.controller_period


def _points():
    gs = load_gains()
    rng = np.random.default_rng(7)
    pts = [(float(v), float(w)) for v in gs.vx_axis for w in gs.omega_axis]
    pts += [(float(rng.uniform(-2, 2)), float(rng.uniform(-1, 1))) for _ in range(300)]
    pts += [(v, w) for v in (0.0, 0.005, 0.01, 0.02, 0.05, 0.1) for w in (0.0, 0.01, 0.05, 0.1)]
    return gs, pts


def _maps(gs, vx, w):
    g = gs.interpolate(vx, w)
    A, C = augmented_model(VEH, vx, w, leak=gs.disturbance_leak)
    L = np.vstack([g["L_x"], g["L_d"][3:6], g["L_w"]])
    explicit = np.eye(11) + H * (A - L @ C)
    D = np.zeros(11)
    D[3:6] = lpv.friction_stiffness(VEH, vx, w)
    semi = explicit.copy()
    semi[3:6] -= (H * D[3:6] / (1.0 + H * D[3:6]))[:, None] * (semi[3:6] - np.eye(11)[3:6])
    return explicit, semi, A - L @ C


def _radius(M):
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def test_one_explicit_step_is_unstable_at_standstill():
    gs, _ = _points()
    explicit, semi, _ = _maps(gs, 0.0, 0.0)
    assert _radius(explicit) > 2.0          # measured 2.35: why the implicit friction step
    assert _radius(semi) < 1.0


def test_the_semi_implicit_step_is_stable_wherever_the_continuous_observer_is():
    gs, pts = _points()
    worst = 0.0
    for vx, w in pts:
        _, semi, Acl = _maps(gs, vx, w)
        assert np.max(np.linalg.eigvals(Acl).real) < 0.0, (vx, w)
        worst = max(worst, _radius(semi))
    assert worst < 1.0


@pytest.mark.parametrize("vx,w", [(0.0, 0.0), (0.3, 0.1), (1.0, -0.5), (-1.5, 0.9)])
def test_friction_stiffness_is_the_friction_part_of_the_diagonal(vx, w):
    D = lpv.friction_stiffness(VEH, vx, w)
    hB, eps, F0 = VEH.half_B, VEH.eps_friction, VEH.rolling_force
    pL = lpv.friction_slope(VEH, vx - hB * w)
    pR = lpv.friction_slope(VEH, vx + hB * w)
    lat = F0 * (1 / (abs(vx - hB * w) + eps) + 1 / (abs(vx + hB * w) + eps)) / VEH.M
    assert D == pytest.approx(((pL + pR) / VEH.M, lat, hB * hB * (pL + pR) / VEH.I), rel=1e-12)
    # with no side slip and v_y = 0 they are exactly minus the Jacobian's diagonal entries
    A = lpv.state_matrix(VEH, lpv.scheduling((0.0, 0.0, 0.0, vx, 0.0, w)), side_slip=False)
    assert -A[3, 3] == pytest.approx(D[0], rel=1e-9)
    assert -A[5, 5] == pytest.approx(D[2], rel=1e-9)


def test_the_defaults_are_one_step_with_the_implicit_friction():
    og = ObserverGains()
    assert og.substeps == 1 and og.implicit_friction


def test_the_controllers_integrate_the_leak_the_tables_were_designed_with():
    from firmware_model.controllers import make_controller
    from firmware_model.programs.registry import build_program

    gs = load_gains()
    # no leak since issue 19 (docs/synthesis.md §4: the truth plant's lateral force)
    assert gs.disturbance_leak == (0.0, 0.0, 0.0)
    assert make_controller("ftc").obs.g.d_leak == gs.disturbance_leak
    import dataclasses

    from firmware_model.programs import ftc as ftc_program
    from firmware_model.programs.registry import program_gains

    with_leak = dataclasses.replace(gs, spec={**gs.spec, "h2": {
        **gs.spec["h2"], "leak_disturbance": [0, 0.05, 0]}})
    assert with_leak.disturbance_leak == (0.0, 0.05, 0.0)
    plain = build_program("ftc").text()
    leaky = ftc_program.build(DEFAULT, program_gains("ftc"), gainset=with_leak).text()
    assert leaky != plain   # the program reads the leak from the gain file


def test_the_lateral_disturbance_is_held_until_the_tests_arm(monkeypatch):
    """ObserverGains.hold_lateral_until_armed (docs/synthesis.md §4): d_y stays 0 during the
    start-up transient of E2 and moves once the residual tests are armed; the program holds
    it the same way (its text differs with the hold off)."""
    import dataclasses

    from firmware_model.controllers import make_controller
    from firmware_model.programs import ftc as ftc_program
    from firmware_model.programs.registry import program_gains
    from hil.sim.runner import run
    from hil.sim.scenarios import get_scenario

    ctrl = make_controller("ftc")
    res = run(get_scenario("E2"), ctrl, seed=0, duration=12.0)
    assert not ctrl.flag_times and ctrl.armed  # fault-free: armed, nothing flagged
    t = res.trace.t
    est = res.trace.estimates
    d_y = est["d_hat"][:, 4]
    moving = np.flatnonzero(d_y != 0.0)
    assert moving.size, "d_y never moved after arming"
    first = moving[0]
    assert t[first] >= ctrl.gains.arm_time  # held through at least the arming time
    assert np.all(d_y[:first] == 0.0) and est["x_hat"][first - 1, 4] != 0.0
    gs = load_gains()
    held_text = ftc_program.build(DEFAULT, program_gains("ftc"), gainset=gs).text()
    held = ftc_program.ObserverGains
    monkeypatch.setattr(ftc_program, "ObserverGains", lambda: dataclasses.replace(
        held(), hold_lateral_until_armed=False))
    free_text = ftc_program.build(DEFAULT, program_gains("ftc"), gainset=gs).text()
    assert held_text != free_text


def test_the_pose_estimate_starts_as_the_running_mean_of_the_first_samples():
    """ObserverGains.startup_samples (docs/ftc.md §2, "Start-up"): on E2 (0.5 m GNSS noise)
    the estimate is within 0.3 m of the truth from 1 s on through the start-up transient
    (without the running mean it is still 1.03 m off on seed 1: the first sample decaying
    at the H2 design's rate); the program mirrors it (ftc-fixed within 1 cm of ftc)."""
    import dataclasses

    from firmware_model.controllers import make_controller
    from hil.sim.runner import run
    from hil.sim.scenarios import get_scenario

    def start_error(name, samples=None):
        ctrl = make_controller(name)
        if samples is not None:
            ctrl.obs.g = dataclasses.replace(ctrl.obs.g, startup_samples=samples)
        tr = run(get_scenario("E2"), ctrl, seed=1, duration=3.0).trace
        e = np.hypot(*(tr.estimates["x_hat"][:, :2] - tr.state[:, :2]).T)
        return tr.t, e, tr.estimates["x_hat"][:, :2]

    t, e, xh = start_error("ftc")
    _, e_off, _ = start_error("ftc", samples=0)
    _, e_fixed, xh_fixed = start_error("ftc-fixed")
    assert e[t >= 1.0].max() < 0.3
    assert e_off[t >= 1.0].max() > 0.8           # the defect the start-up fixes
    assert e_fixed[t >= 1.0].max() < 0.3
    assert np.abs(xh - xh_fixed).max() < 0.01
