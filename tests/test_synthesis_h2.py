"""The noise-aware H2 observer LMI: it is the Kalman-Bucy gain, and the committed tables are it."""

import numpy as np
import pytest
import scipy.linalg as sla

from firmware_model.gains import load_gains
from firmware_model.params import DEFAULT
from firmware_model.synthesis_h2 import H2Spec, _noise_matrices, augmented_model, h2_gain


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


def test_committed_tables_are_the_h2_gains_at_the_nodes():
    gs = load_gains()
    i, j = 6, 2  # v_x = 1 m/s, omega = 0
    vx, w = gs.vx_axis[i], gs.omega_axis[j]
    assert (vx, w) == (1.0, 0.0)
    A, C = augmented_model(DEFAULT.vehicle, vx, w, leak=gs.disturbance_leak)
    G, R = _noise_matrices(H2Spec(**{k: tuple(v) if isinstance(v, list) else v
                                     for k, v in gs.spec["h2"].items()}))
    L, _, _ = h2_gain(A, C, G, R)
    peak = np.abs(L).max()
    assert np.abs(gs.tables["L_x"][i, j] - L[:6]).max() < 1e-3 * peak
    assert np.abs(gs.tables["L_d"][i, j][3:6] - L[6:9]).max() < 1e-3 * peak
    assert np.abs(gs.tables["L_w"][i, j] - L[9:11]).max() < 1e-3 * peak


def test_interpolated_h2_observer_is_stable_inside_the_box():
    gs = load_gains()
    rep = gs.report["h2"]
    assert rep["min_decay_rate_per_s"] > 0
    assert rep["min_decay_rate_interior_per_s"] > 0
