"""The noise-aware H2 observer LMI: it is the Kalman-Bucy gain, and the committed tables are it."""

import numpy as np
import pytest
import scipy.linalg as sla

from firmware_model.gains import load_gains
from firmware_model.params import DEFAULT
from firmware_model.synthesis_h2 import (
    H2Spec,
    _noise_matrices,
    augmented_model,
    h2_gain,
    in_friction_band,
    kalman_gain,
)


@pytest.mark.parametrize("v_x, omega", [(1.0, 0.1), (-1.5, 0.5), (2.0, -1.0), (0.0, 0.0)])
def test_h2_lmi_is_the_riccati_kalman_filter(v_x, omega):
    A, C = augmented_model(DEFAULT.vehicle, v_x, omega, leak=H2Spec().leak_disturbance)
    G, R = _noise_matrices(H2Spec())
    L, P, status = h2_gain(A, C, G, R)
    assert status in ("optimal", "optimal_inaccurate")
    S = sla.solve_continuous_are(A.T, C.T, G @ G.T, R)
    # the LMI's optimum is the steady-state error covariance of the Kalman-Bucy filter
    # (at standstill the Riccati solution has condition number ~2e4: the solver's tolerance
    # shows as 0.14 % in the trace)
    tol = 1e-3 if v_x != 0.0 else 5e-3
    assert np.trace(np.linalg.inv(P)) == pytest.approx(np.trace(S), rel=tol)
    assert np.max(np.linalg.eigvals(A - L @ C).real) < 0
    if v_x != 0.0:
        # moving: the optimum is sharp and the gain is the Kalman gain; at standstill the
        # slip offset is barely observable, the optimum is flat and the gains may differ
        L_are = S @ C.T @ np.linalg.inv(R)
        assert np.abs(L - L_are).max() < 1e-3 * np.abs(L_are).max()


def _committed_spec(gs):
    return H2Spec(**{k: tuple(v) if isinstance(v, list) else v for k, v in gs.spec["h2"].items()})


@pytest.mark.parametrize("i, j", [(6, 2), (0, 0), (8, 4), (5, 1)])
def test_committed_tables_are_the_kalman_gains_at_the_nodes(i, j):
    gs = load_gains()
    spec = _committed_spec(gs)
    vx, w = gs.vx_axis[i], gs.omega_axis[j]
    A, C = augmented_model(DEFAULT.vehicle, vx, w, leak=gs.disturbance_leak)
    G, R = _noise_matrices(spec)
    L, _ = kalman_gain(A, C, G, R)
    peak = np.abs(L).max()
    # the Riccati solution is unique: the committed file holds it to rounding, not to a
    # solver tolerance
    assert np.abs(gs.tables["L_x"][i, j] - L[:6]).max() < 1e-8 * peak
    assert np.abs(gs.tables["L_d"][i, j][3:6] - L[6:9]).max() < 1e-8 * peak
    assert np.abs(gs.tables["L_w"][i, j] - L[9:11]).max() < 1e-8 * peak
    # and the LMI, solved by Clarabel, certifies it: the same optimum, to the solver's gap
    _, P, status = h2_gain(A, C, G, R)
    assert status in ("optimal", "optimal_inaccurate")
    S = sla.solve_continuous_are(A.T, C.T, G @ G.T, R)
    assert np.trace(np.linalg.inv(P)) == pytest.approx(np.trace(S), rel=1e-3)


def test_the_standstill_node_takes_the_gain_just_outside_the_friction_band():
    gs = load_gains()
    spec = _committed_spec(gs)
    assert spec.standstill_vx == 0.1
    i = list(gs.vx_axis).index(0.0)
    G, R = _noise_matrices(spec)
    for j, w in enumerate(gs.omega_axis):
        A0, C0 = augmented_model(DEFAULT.vehicle, 0.0, w, leak=gs.disturbance_leak)
        L0, _ = kalman_gain(A0, C0, G, R)
        if not in_friction_band(DEFAULT.vehicle, 0.0, w, spec.standstill_vx):
            # turning on the spot: the tracks move, the node is the plain Kalman gain
            assert w != 0.0
            assert np.abs(gs.tables["L_x"][i, j] - L0[:6]).max() < 1e-8 * np.abs(L0).max()
            continue
        assert w == 0.0
        Ls = [kalman_gain(*augmented_model(DEFAULT.vehicle, s * spec.standstill_vx, w,
                                           leak=gs.disturbance_leak), G, R)[0]
              for s in (-1.0, 1.0)]
        L = 0.5 * (Ls[0] + Ls[1])
        assert np.abs(gs.tables["L_x"][i, j] - L[:6]).max() < 1e-8 * np.abs(L).max()
        assert np.abs(gs.tables["L_d"][i, j][3:6] - L[6:9]).max() < 1e-8 * np.abs(L).max()
        # exactly at rest the v_x gain from the wheel speeds collapses (the friction
        # stiffness is 100 F0 there), which the table must not interpolate over a cell
        assert L0[3, 3] < 0.2 * L[3, 3]
        # and the node's gain still stabilises the linearisation at rest
        assert np.max(np.linalg.eigvals(A0 - L @ C0).real) < 0


def test_interpolated_h2_observer_is_stable_inside_the_box():
    gs = load_gains()
    rep = gs.report["h2"]
    assert rep["min_decay_rate_per_s"] > 0
    assert rep["min_decay_rate_interior_per_s"] > 0
