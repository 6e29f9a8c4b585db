"""The truth plant's physics (hil/sim/truth.py, docs/model.md "The truth plant"): energy balance,
top speed at full torque, the turning moment on the E1 circle against Wong's closed form, the
slip's sign in reverse, no creep below breakaway, traction saturation, the motor envelope; and
the batched form bit-identical to the scalar one."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from firmware_model.errors import UserError
from firmware_model.params import DEFAULT
from hil.sim.truth import (
    TRUTH,
    BatchedTruthPlant,
    Ground,
    Patch,
    TruthPlant,
    envelope,
    motor_limit,
    steady_turn,
    truth_forces,
)

VEH = DEFAULT.vehicle
W_TRACK = 0.5 * VEH.M * VEH.g


def _run(cmd_L, cmd_R, seconds, x0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), eta=(1.0, 1.0),
         truth=TRUTH):
    p = TruthPlant(DEFAULT, x0, truth)
    for _ in range(int(round(seconds / DEFAULT.timing.controller_period))):
        p.step_command(cmd_L, cmd_R, *eta, DEFAULT.timing.substeps)
    return p


def _random_states(rng, n):
    s = np.zeros((n, 10))
    s[:, 0:2] = rng.uniform(-20, 20, (n, 2))
    s[:, 2] = rng.uniform(-math.pi, math.pi, n)
    s[:, 3] = np.where(rng.random(n) < 0.3, rng.uniform(-0.01, 0.01, n), rng.uniform(-3, 3, n))
    s[:, 4] = rng.uniform(-0.3, 0.3, n)
    s[:, 5] = np.where(rng.random(n) < 0.3, rng.uniform(-0.01, 0.01, n), rng.uniform(-1, 1, n))
    s[:, 8:10] = rng.uniform(-40, 40, (n, 2))
    return s


def test_power_balance_and_every_resistance_dissipates():
    """d/dt of the kinetic energy (the drivetrain's rotation included) equals the power of the
    drive forces, resistances and gravity, at random sliding states; each resistance takes
    energy out (the paper model's F_l puts some in: docs/model.md); the motors deliver at least
    the drive forces' power (slip losses are >= 0)."""
    rng = np.random.default_rng(11)
    slope = replace(TRUTH, ground=Ground(slope_x=0.1))
    Mj = TRUTH.J_drive / VEH.r ** 2
    Mx = VEH.M + 2 * Mj
    I_eff = VEH.I + 2 * Mj * VEH.half_B ** 2
    checked = 0
    for s in _random_states(rng, 400):
        vx, vy, w = s[3], s[4], s[5]
        vL, vR = vx - VEH.half_B * w, vx + VEH.half_B * w
        if min(abs(vL), abs(vR)) < TRUTH.v_stick or abs(w) < TRUTH.w_stick:
            continue                     # the stick bands hold, they do not slide
        f = truth_forces(VEH, slope, s)
        d = f["deriv"]
        dKE = Mx * vx * d[3] + VEH.M * vy * d[4] + I_eff * w * d[5]
        P = ((f["G_L"] + f["Rf_L"]) * vL + (f["G_R"] + f["Rf_R"]) * vR + f["F_lat"] * vy
             + f["M_z"] * w + f["Fg_x"] * vx + f["Fg_y"] * vy)
        assert dKE == pytest.approx(P, rel=1e-9, abs=1e-9)
        assert f["Rf_L"] * vL <= 0 and f["Rf_R"] * vR <= 0
        assert f["F_lat"] * vy <= 1e-12 and f["M_z"] * w <= 1e-12
        for side, v in (("L", vL), ("R", vR)):
            tau = s[8] if side == "L" else s[9]
            assert tau * f[f"Omega_{side}"] >= f[f"G_{side}"] * v - 1e-9
        checked += 1
    assert checked > 100


def test_top_speed_at_full_torque_matches_the_envelope():
    p = _run(40.0, 40.0, 30.0)
    v_top = envelope(radii=(math.inf,))["rows"][0]["v_max"]
    assert 3.0 < p.x[3] < 4.5
    assert p.x[3] == pytest.approx(v_top, rel=0.01)
    Om = p.wheel_speeds()[0]
    assert p.last_tau_eff[0] * Om <= TRUTH.P_max + 1e-6
    assert Om < TRUTH.omega_0


def test_e1_turning_moment_against_wongs_closed_form():
    """Steady circle R = 10 m at 1 m/s: the tracks' moment (tau_R - tau_L) B / (2 r) balances the
    turning resistance mu_t W L / 4 with Kitano-Kuma's mu_t = mu_max / (0.925 + 0.15 R / B)."""
    st = steady_turn(1.0, 10.0)
    mu_t = TRUTH.mu_lateral / (0.925 + 0.15 * 10.0 / VEH.B)
    wong = mu_t * VEH.M * VEH.g * VEH.L / 4.0
    moment = (st["tau_R"] - st["tau_L"]) / VEH.r * VEH.half_B
    assert moment == pytest.approx(wong, rel=0.03)
    assert 13.0 <= st["tau_R"] - st["tau_L"] <= 44.0     # the range for this vehicle
    # and the simulated plant settles there: hold the steady torques, it drives the circle
    x0 = (0, 0, 0, 1.0, st["v_y"], 0.1, 0, 0, st["tau_L"], st["tau_R"])
    p = _run(st["tau_L"], st["tau_R"], 20.0, x0=x0)
    assert p.x[3] == pytest.approx(1.0, abs=1e-3)
    assert p.x[5] == pytest.approx(0.1, abs=1e-4)


def test_slip_follows_force_times_direction():
    fwd = _run(10.0, 10.0, 5.0)
    rev = _run(-10.0, -10.0, 5.0)
    for p in (fwd, rev):
        (Om, _), (i, _) = p.wheel_speeds(), p.slip
        assert i > 0                                     # driving: the wheel turns faster
        assert abs(Om) * VEH.r > abs(p.x[3])
    assert rev.x[3] < 0 < fwd.x[3]
    # braking forwards (torque against the motion): the wheel turns slower than the ground
    s = np.array([0, 0, 0, 1.5, 0, 0, 0, 0, -10.0, -10.0])
    f = truth_forces(VEH, TRUTH, s)
    assert f["slip_L"] < 0 and f["Omega_L"] * VEH.r < 1.5


def test_no_creep_below_breakaway():
    below = TRUTH.f_static * W_TRACK * VEH.r * 0.9       # per track, just below breakaway
    p = _run(below, below, 10.0)
    assert abs(p.x[0]) < 1e-6 and abs(p.x[3]) < 1e-6
    above = TRUTH.f_static * W_TRACK * VEH.r * 1.2
    assert _run(above, above, 10.0).x[0] > 0.5
    # a torque difference below the turning breakaway: no yaw creep either
    q = _run(-8.0, 8.0, 10.0)
    assert abs(q.x[2]) < 1e-6


def test_traction_saturates():
    F_peak = TRUTH.mu_peak * W_TRACK
    s = np.array([0, 0, 0, 1.0, 0, 0, 0, 0, 40.0, 30.0])
    f = truth_forces(VEH, TRUTH, s)
    assert 40.0 / VEH.r > F_peak
    assert f["G_L"] == pytest.approx(F_peak)             # the force stops growing
    assert f["slip_L"] == pytest.approx(TRUTH.slip_max)  # the track spins
    assert f["G_R"] == pytest.approx(30.0 / VEH.r) and f["slip_R"] < 0.3
    # a patch of lower adhesion lowers the limit where the vehicle stands on it
    icy = replace(TRUTH, ground=Ground(patches=(Patch(-1, 1, -1, 1, 0.5),)))
    assert truth_forces(VEH, icy, s)["G_L"] == pytest.approx(0.5 * F_peak)


def test_motor_envelope_and_lag():
    assert motor_limit(10.0, 1.0) == VEH.tau_max
    assert motor_limit(60.0, 1.0) == pytest.approx(TRUTH.P_max / 60.0)
    assert motor_limit(60.0, -1.0) == VEH.tau_max        # braking: the current limit only
    assert motor_limit(TRUTH.omega_0 + 1, 1.0) == 0.0
    p = TruthPlant(DEFAULT)
    p.step_command(20.0, 20.0, 1.0, 0.6, 1)             # 1 ms: the lag has barely started
    assert 0 < p.last_tau_eff[0] < 2.0
    p = _run(20.0, 20.0, 0.5, eta=(1.0, 0.6))
    assert p.last_tau_eff[1] == pytest.approx(0.6 * p.last_tau_eff[0], rel=0.05)


def test_batched_truth_plant_is_bit_identical_to_the_scalar_one():
    rng = np.random.default_rng(3)
    B = 48
    tp = replace(TRUTH, ground=Ground(slope_x=0.05, patches=(Patch(-5, 5, -5, 5, 0.6),)))
    s0 = _random_states(rng, B)
    cmd = rng.uniform(-60, 60, (3, B, 2))
    cmd[0, :5, 0] = np.nan
    eta = rng.uniform(0.4, 1.0, (B, 2))
    bp = BatchedTruthPlant(DEFAULT, s0[:, :8], tp)
    bp.s[8], bp.s[9] = s0[:, 8].copy(), s0[:, 9].copy()
    for k in range(3):
        bp.step_command(cmd[k, :, 0], cmd[k, :, 1], eta[:, 0], eta[:, 1], 10)
    for j in range(B):
        p = TruthPlant(DEFAULT, tuple(s0[j]), tp)
        for k in range(3):
            p.step_command(cmd[k, j, 0], cmd[k, j, 1], eta[j, 0], eta[j, 1], 10)
        assert [float(v[j]) for v in bp.s] == p.s, j


def test_ground_from_a_scenario_file_is_validated():
    g = Ground.from_dict({"slope_x": 0.05, "patches": [
        {"x0": 0, "x1": 5, "y0": -1, "y1": 1, "mu_scale": 0.5}]})
    assert g.patches[0].mu_scale == 0.5 and Ground.from_dict(g.to_dict()) == g
    for bad in ({"slope": 0.1}, {"slope_x": 2.0}, {"patches": [{"x0": 1}]},
                {"patches": [{"x0": 5, "x1": 0, "y0": 0, "y1": 1, "mu_scale": 1}]},
                {"slope_x": float("nan")}):
        with pytest.raises(UserError):
            Ground.from_dict(bad)
