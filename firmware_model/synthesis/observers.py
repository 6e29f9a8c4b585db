"""The scheduled and constant observer designs (``run_synthesis``) and the small-gain check.

Part of ``firmware_model.synthesis`` (its module docstring has the method).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from firmware_model import lpv
from firmware_model.params import DEFAULT, Params, Vehicle
from firmware_model.synthesis.grid import (
    _vy_samples,
    bilinear_weights,
    check_points,
    grid_axes,
    interpolate_table,
    rate_factor,
    sample_points,
)
from firmware_model.synthesis.lmi import (
    _decay,
    _LMIProblem,
    _raise_infeasible,
    _solve_with_fallback,
    _spectral,
    _sqrtm,
)
from firmware_model.synthesis.model import (
    composite_closed_loop,
    disturbance_matrix,
    disturbance_residual_map,
    efficiency_gain_matrix,
    output_scale,
    wheel_residual_map,
)
from firmware_model.synthesis.spec import InfeasibleLMIError, SynthesisSpec


@dataclass
class SynthesisResult:
    """Raw output of ``run_synthesis``: tables (physical units), constants, P's, report."""

    vx_axis: np.ndarray
    w_axis: np.ndarray
    tables: dict[str, np.ndarray]       # name -> (n_vx, n_omega, rows, cols)
    constants: dict[str, np.ndarray]    # name -> matrix
    lyapunov: dict[str, np.ndarray]     # name -> P (scaled coordinates)
    report: dict


def _solve_scheduled(observer: str, n: int, m: int, veh: Vehicle, spec: SynthesisSpec,
                     samples, Afun, Cfun, alpha: float, floor: float):
    """Build and solve one scheduled common-P LMI; returns P, Y tables, solver info, items."""
    vxa, wa = grid_axes(spec)
    nw = len(wa)
    pb = _LMIProblem(n, m, len(vxa) * nw)
    items = []
    for vx, w in samples:
        wts = [(i * nw + j, c) for i, j, c in bilinear_weights(vxa, wa, vx, w)]
        a = alpha * rate_factor(veh, spec, vx, w, floor)
        for vy in _vy_samples(veh, spec, vx, w):
            A = Afun(vx, vy, w)
            C = Cfun(vx, vy, w)
            pb.add(A, C, wts, a, (vx, vy, w))
            on_node = any(c == 1.0 for _, c in wts)
            if on_node:
                items.append((A, C, a, {"v_x": vx, "v_y": vy, "omega": w}))
    res, status, used, elapsed = pb.solve(spec, spec.gain_bound, spec.weight_P, observer)
    if res is None:
        _raise_infeasible(observer, items, status, spec, spec.gain_bound)
    P, Y = res
    L = np.linalg.solve(P, Y.transpose(1, 0, 2).reshape(n, -1)).reshape(n, -1, m)
    L = L.transpose(1, 0, 2).reshape(len(vxa), nw, n, m)
    info = {"solver": used, "status": status, "solve_time_s": round(elapsed, 3),
            "n_lmi": len(pb.rows), "n_samples": len(samples)}
    return P, L, info


def _scheduled_report(veh, spec, P, lmi_samples, all_samples, checks, Acl_scaled, alpha,
                      floor, info, L_phys):
    """Decay rates of one scheduled observer.

    ``decay_rate``: min over the LMI samples of the rate certified by the common P
    (V = e^T P e decreases at least as exp(-2 alpha t) there); ``decay_rate_moving``: the same
    where both tracks move faster than v_observable; ``decay_rate_spectral_min``: min of
    -max Re eig of the closed loop over all samples (also those not in this LMI) and the random
    check points; ``lyapunov_decay_all_samples``: the common-P rate over all samples.
    """
    cert = []
    cert_moving = []
    shortfall = 0.0
    for vx, w in lmi_samples:
        moving = rate_factor(veh, spec, vx, w, 0.0) >= 1.0
        required = alpha * rate_factor(veh, spec, vx, w, floor)
        for vy in _vy_samples(veh, spec, vx, w):
            d = _decay(P, Acl_scaled(vx, vy, w))
            shortfall = max(shortfall, required - d)
            cert.append(d)
            if moving:
                cert_moving.append(d)
    spec_s = []
    cert_all = []
    for vx, w in all_samples:
        for vy in _vy_samples(veh, spec, vx, w):
            A = Acl_scaled(vx, vy, w)
            spec_s.append(_spectral(A))
            cert_all.append(_decay(P, A))
    spec_c = [_spectral(Acl_scaled(vx, vy, w)) for vx, vy, w in checks]
    ev = np.linalg.eigvalsh(P)
    return {
        "dimension": int(P.shape[0]),
        "alpha_design": alpha,
        "rest_factor": floor,
        "decay_rate": float(min(cert)),
        "decay_rate_moving": float(min(cert_moving)) if cert_moving else None,
        "decay_rate_spectral_min": float(min(min(spec_s), min(spec_c))),
        "decay_rate_check_points_min": float(min(spec_c)),
        "lyapunov_decay_all_samples": float(min(cert_all)),
        "lmi_shortfall_max": float(shortfall),
        "cond_P": float(ev.max() / ev.min()),
        "gain_abs_max": float(np.abs(L_phys).max()),
        **info,
    }


def run_synthesis(params: Params = DEFAULT, spec: SynthesisSpec | None = None) -> SynthesisResult:
    """Solve all observer LMIs for a parameter set; deterministic (one solver thread).

    Raises InfeasibleLMIError naming the observer, the vertex and the solver status.
    """
    spec = SynthesisSpec() if spec is None else spec
    t_start = time.perf_counter()
    f = _design_frame(params, spec)
    obs: dict = {}
    report: dict = {"observers": obs}
    P_x, L_x, obs["state"] = _state_observer(f)
    P_d, L_d, obs["disturbance"] = _disturbance_observer(f, L_x)
    P_w, L_w, obs["wheel_fault"] = _wheel_fault_observer(f, L_x, L_d)
    # 4. Position-sensor fault residual filter: f_p' = L_p (y_p - C_p x_hat - f_p), error
    #    e' = -L_p e: He(P (-L_p)) <= -2 alpha_p P, rotation-invariant (diag(l, l, l_theta)).
    P_p, L_p, info_p = _solve_constant("position_fault", spec, spec.alpha_p,
                                       [np.eye(3)], structure="xy_theta")
    obs["position_fault"] = _constant_report(P_p, [-L_p], spec.alpha_p, info_p, L_p)
    P_e, K_eta, obs["efficiency"] = _efficiency_observer(f)
    report["composite"] = _composite_report(f, L_x, L_d, L_w, params.timing.controller_period)
    etas = {
        "x": 2.0 * obs["state"]["decay_rate_moving"],
        "d": 2.0 * obs["disturbance"]["decay_rate_moving"],
        "p": 2.0 * obs["position_fault"]["decay_rate"],
        "w": 2.0 * obs["wheel_fault"]["decay_rate_moving"],
    }
    report["small_gain"] = small_gain_sum(etas)
    report["small_gain_design"] = _small_gain_design(
        f, etas, {"x": P_x, "d": P_d, "w": P_w}, (L_x, L_d, L_w), P_p, L_p)
    report["samples"] = {"n_points": len(f.samples), "n_check_points": len(f.checks),
                         "vy_samples": "{-b, 0, b}"}
    report["synthesis_time_s"] = round(time.perf_counter() - t_start, 3)

    Ld_full = np.zeros((len(f.vxa), len(f.wa), 6, 5))
    for j, r in enumerate(spec.disturbance_rows):
        Ld_full[:, :, r, :] = L_d[:, :, j, :]
    tables = {"L_x": L_x, "L_d": Ld_full, "L_w": L_w}
    constants = {"L_p": L_p, "K_eta": K_eta}
    lyap = {"P_x": P_x, "P_d": P_d, "P_w": P_w, "P_p": P_p, "P_eta": P_e}
    return SynthesisResult(f.vxa, f.wa, tables, constants, lyap, report)


@dataclass
class _DesignFrame:
    """What ``run_synthesis``'s observer designs share: the design model, the grid and its
    samples, and the scalings (state ``Dx``, outputs ``Sy``, disturbances ``Dd``, wheel
    faults ``Dw``)."""

    spec: SynthesisSpec
    veh: Vehicle
    ss: float
    vxa: np.ndarray
    wa: np.ndarray
    samples: list
    checks: list
    C: np.ndarray
    Sy: np.ndarray
    iSy: np.ndarray
    Dx: np.ndarray
    E: np.ndarray
    Dd: np.ndarray
    Dw: np.ndarray

    def interp(self, T, vx, w):
        return interpolate_table(T, self.vxa, self.wa, vx, w)

    def composite(self, L_x, L_d, L_w, vx, vy, w):
        """The coupled error dynamics of the state, disturbance and wheel-fault observers."""
        return composite_closed_loop(self.veh, self.interp(L_x, vx, w), self.interp(L_d, vx, w),
                                     self.interp(L_w, vx, w), self.E, vx, vy, w, self.ss)


def _design_frame(params: Params, spec: SynthesisSpec) -> _DesignFrame:
    veh = spec.model_vehicle(params)
    vxa, wa = grid_axes(spec)
    samples = sample_points(veh, spec)
    checks = check_points(veh, spec)
    C = lpv.output_matrix(veh)
    Sy = output_scale(params)
    Dx = np.asarray(spec.state_scale, dtype=float)
    if Dx.shape != (6,):
        raise ValueError(f"state_scale must have 6 entries, got {spec.state_scale!r}")
    E = disturbance_matrix(spec)
    if len(spec.disturbance_scale) != 3:
        raise ValueError(f"disturbance_scale needs 3 entries (v_x, v_y, omega rows), got "
                         f"{spec.disturbance_scale!r}")
    Dd = np.array([spec.disturbance_scale[r - 3] for r in spec.disturbance_rows], dtype=float)
    return _DesignFrame(spec, veh, spec.side_slip, vxa, wa, samples, checks, C, Sy, 1.0 / Sy,
                        Dx, E, Dd, Sy[3:].copy())


def _state_observer(f: _DesignFrame):
    """1. State observer: He(P Ab - Y Cb) + 2 alpha P <= 0, Ab = Dx^-1 A_b Dx,
    Cb = Sy^-1 C Dx. Returns P, the gain table (physical units) and its report."""
    veh, spec, Dx, iSy = f.veh, f.spec, f.Dx, f.iSy
    Cb = (iSy[:, None] * f.C) * Dx[None, :]

    def A_x(vx, vy, w):
        return lpv.body_state_matrix(veh, vx, vy, w, side_slip=f.ss) / Dx[:, None] * Dx[None, :]

    samples_x = sample_points(veh, spec, spec.state_near_rest_speeds)
    P_x, Lb_x, info = _solve_scheduled("state", 6, 5, veh, spec, samples_x, A_x,
                                       lambda *a: Cb, spec.alpha_x, spec.rest_factor_x)
    L_x = Dx[None, None, :, None] * Lb_x * iSy[None, None, None, :]

    def Acl_x(vx, vy, w):
        Lb = f.interp(Lb_x, vx, w)
        return A_x(vx, vy, w) - Lb @ Cb

    rep = _scheduled_report(veh, spec, P_x, samples_x, f.samples, f.checks, Acl_x,
                            spec.alpha_x, spec.rest_factor_x, info, L_x)
    return P_x, L_x, rep


def _disturbance_observer(f: _DesignFrame, L_x):
    """2. Disturbance observer on the quasi-static residual map H_d (scaled: Sy^-1 H_d Dd)."""
    veh, spec, iSy, Dd = f.veh, f.spec, f.iSy, f.Dd
    nd = f.E.shape[1]

    def H_d(vx, vy, w):
        H = disturbance_residual_map(veh, f.interp(L_x, vx, w), f.E, vx, vy, w, f.ss)
        return (iSy[:, None] * H) * Dd[None, :]

    zero_d = np.zeros((nd, nd))
    P_d, Lb_d, info = _solve_scheduled("disturbance", nd, 5, veh, spec, f.samples,
                                       lambda *a: zero_d, H_d, spec.alpha_d,
                                       spec.rest_factor_d)
    L_d = Dd[None, None, :, None] * Lb_d * iSy[None, None, None, :]

    def Acl_d(vx, vy, w):
        return -f.interp(Lb_d, vx, w) @ H_d(vx, vy, w)

    rep = _scheduled_report(veh, spec, P_d, f.samples, f.samples, f.checks, Acl_d,
                            spec.alpha_d, spec.rest_factor_d, info, L_d)
    return P_d, L_d, rep


def _wheel_fault_observer(f: _DesignFrame, L_x, L_d):
    """3. Wheel-speed fault observer on H_w (state and disturbance quasi-static)."""
    veh, spec, iSy, Dw = f.veh, f.spec, f.iSy, f.Dw

    def H_w(vx, vy, w):
        H = wheel_residual_map(veh, f.interp(L_x, vx, w), f.interp(L_d, vx, w), f.E, vx, vy,
                               w, f.ss)
        return (iSy[:, None] * H) * Dw[None, :]

    zero_w = np.zeros((2, 2))
    P_w, Lb_w, info = _solve_scheduled("wheel_fault", 2, 5, veh, spec, f.samples,
                                       lambda *a: zero_w, H_w, spec.alpha_w,
                                       spec.rest_factor_w)
    L_w = Dw[None, None, :, None] * Lb_w * iSy[None, None, None, :]

    def Acl_w(vx, vy, w):
        return -f.interp(Lb_w, vx, w) @ H_w(vx, vy, w)

    rep = _scheduled_report(veh, spec, P_w, f.samples, f.samples, f.checks, Acl_w,
                            spec.alpha_w, spec.rest_factor_w, info, L_w)
    return P_w, L_w, rep


def _efficiency_observer(f: _DesignFrame):
    """5. Efficiency observer: e' = -K G(u) e over the excited torque grid."""
    veh, spec = f.veh, f.spec
    G_list = []
    u_vertices = []
    for uL in (-veh.tau_max, -spec.u_min, spec.u_min, veh.tau_max):
        for uR in (-veh.tau_max, -spec.u_min, spec.u_min, veh.tau_max):
            G_list.append(efficiency_gain_matrix(veh, (uL, uR), spec.eps_u))
            u_vertices.append({"tau_L": uL, "tau_R": uR})
    P_e, K_eta, info_e = _solve_constant("efficiency", spec, spec.alpha_eta, G_list,
                                         structure="full", vertices=u_vertices)
    rep = _constant_report(P_e, [-K_eta @ G for G in G_list], spec.alpha_eta, info_e, K_eta)
    return P_e, K_eta, rep


def _composite_report(f: _DesignFrame, L_x, L_d, L_w, h: float) -> dict:
    """The composite of the three coupled observers (frozen-rho spectral margins)."""
    veh, spec = f.veh, f.spec
    comp = []
    comp_moving = []
    for vx, w in f.samples:
        moving = rate_factor(veh, spec, vx, w, 0.0) >= 1.0
        for vy in _vy_samples(veh, spec, vx, w):
            m = _spectral(f.composite(L_x, L_d, L_w, vx, vy, w))
            comp.append(m)
            if moving:
                comp_moving.append(m)
    comp_c = [_spectral(f.composite(L_x, L_d, L_w, vx, vy, w)) for vx, vy, w in f.checks]
    rad = 0.0
    for vx, w in f.samples:
        for vy in _vy_samples(veh, spec, vx, w):
            M = f.composite(L_x, L_d, L_w, vx, vy, w)
            rad = max(rad, float(np.abs(np.linalg.eigvals(M)).max()))
    return {
        "observers": ["state", "disturbance", "wheel_fault"],
        "decay_rate_spectral_min": float(min(min(comp), min(comp_c))),
        "decay_rate_spectral_moving": float(min(comp_moving)) if comp_moving else None,
        "decay_rate_check_points_min": float(min(comp_c)),
        "spectral_radius_max": rad,
        "euler_h_times_radius": rad * h,
        "note": "frozen-rho eigenvalues of the coupled error dynamics; the position-fault "
                "filter is a cascade (not fed back in the fault-free mode) and the efficiency "
                "observer runs on its own residual",
    }


def _small_gain_design(f: _DesignFrame, etas: dict, Ps: dict, gains, P_p, L_p) -> dict:
    """The small-gain sum with the coupling gains of the designed observers, measured in the
    observers' own Lyapunov norms: K_ij = max over moving samples of
    ||P_i^1/2 M_ij P_j^-1/2||, M_ij the block of the coupled error dynamics through which e_j
    drives e_i (scaled coordinates). ``Ps``: P of "x", "d", "w"; ``gains``: L_x, L_d, L_w."""
    veh, spec = f.veh, f.spec
    nd = f.E.shape[1]
    Dz = np.concatenate([f.Dx, f.Dd, f.Dw])
    blocks = {"x": slice(0, 6), "d": slice(6, 6 + nd), "w": slice(6 + nd, 8 + nd)}
    half = {k: _sqrtm(v) for k, v in Ps.items()}
    ihalf = {k: np.linalg.inv(v) for k, v in half.items()}
    K = {"xd": 0.0, "dx": 0.0, "xf": 0.0, "wx": 0.0, "df": 0.0}
    pairs = {"xd": ("x", "d"), "dx": ("d", "x"), "xf": ("x", "w"), "wx": ("w", "x"),
             "df": ("d", "w")}
    for vx, w in f.samples:
        if rate_factor(veh, spec, vx, w, 0.0) < 1.0:
            continue
        for vy in _vy_samples(veh, spec, vx, w):
            M = f.composite(*gains, vx, vy, w)
            Ms = M / Dz[:, None] * Dz[None, :]
            for key, (i, j) in pairs.items():
                blk = half[i] @ Ms[blocks[i], blocks[j]] @ ihalf[j]
                K[key] = max(K[key], float(np.linalg.norm(blk, 2)))
    Cps = (f.iSy[:3, None] * f.C[:3]) * f.Dx[None, :]
    K["px"] = float(np.linalg.norm(_sqrtm(P_p) @ (-L_p @ Cps) @ ihalf["x"], 2))
    design = small_gain_sum(etas, {"xd": max(K["xd"], K["dx"]),
                                   "xf": max(K["xf"], K["wx"], K["px"]), "df": K["df"]})
    design["coupling_gains"] = K
    design["note"] = ("paper eq. 46 with the designed couplings (largest of each pair); the "
                      "disturbance and wheel-fault observers are integrators with no decay of "
                      "their own, so the small-gain argument cannot certify them: stability "
                      "rests on the time-scale separation (composite eigenvalues)")
    return design


def _solve_constant(observer: str, spec: SynthesisSpec, alpha: float, G_list,
                    structure: str, vertices=None):
    """Constant-gain LMI for e' = -K G_i e: He(-Y G_i) + 2 alpha P <= 0 for all i, Y = P K."""
    import cvxpy as cp

    n = G_list[0].shape[0]
    if structure == "xy_theta":
        p = cp.Variable(2)
        y = cp.Variable(2)
        P = cp.diag(cp.hstack([p[0], p[0], p[1]]))
        Y = cp.diag(cp.hstack([y[0], y[0], y[1]]))
    else:
        P = cp.Variable((n, n), symmetric=True)
        Y = cp.Variable((n, n))
    cons = [P >> np.eye(n), cp.norm(Y, "fro") <= spec.gain_bound]
    for G in G_list:
        M = -Y @ G - G.T @ Y.T + 2.0 * alpha * P
        cons.append(0.5 * (M + M.T) << 0)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(Y) + spec.weight_P * cp.sum_squares(P)), cons)
    t0 = time.perf_counter()
    status, used = _solve_with_fallback(prob, spec, None)
    elapsed = time.perf_counter() - t0
    if status not in ("optimal", "optimal_inaccurate") or P.value is None:
        vertex = None
        for i, G in enumerate(G_list):
            pb = _LMIProblem(n, n, 1)
            pb.add(np.zeros((n, n)), G, [(0, 1.0)], alpha, None)
            res, _, _, _ = pb.solve(spec, spec.gain_bound, 0.0, observer)
            if res is None:
                vertex = vertices[i] if vertices else "for its constant gain (no scheduling)"
                break
        raise InfeasibleLMIError(observer, vertex, status,
                                 f"alpha={alpha:.4g} 1/s with ||Y||_F <= {spec.gain_bound:.4g}")
    Pv = np.asarray(P.value, dtype=float)
    Kv = np.linalg.solve(Pv, np.asarray(Y.value, dtype=float))
    info = {"solver": used, "status": status, "solve_time_s": round(elapsed, 3),
            "n_lmi": len(G_list)}
    return Pv, Kv, info


def _constant_report(P, Acls, alpha, info, K):
    ev = np.linalg.eigvalsh(P)
    return {
        "dimension": int(P.shape[0]),
        "alpha_design": alpha,
        "decay_rate": float(min(_decay(P, A) for A in Acls)),
        "decay_rate_spectral_min": float(min(_spectral(A) for A in Acls)),
        "cond_P": float(ev.max() / ev.min()),
        "gain_abs_max": float(np.abs(K).max()),
        **info,
    }


#: The paper's coupling gains (paper §5): gamma_xd, gamma_xf, gamma_df.
PAPER_GAMMAS = {"xd": 0.3, "xf": 0.4, "df": 0.3}


def small_gain_sum(eta: dict, gammas: dict | None = None) -> dict:
    """The small-gain condition of paper eq. 46-47 with eta_i1 = ``eta[i]``.

    Expanded form (paper eq. 46, with K_xd = K_dx = gamma_xd, K_xf = K_px = K_wx = gamma_xf,
    K_df = gamma_df):
        K_xd^2 (1/(4 eta_x) + 1/(4 eta_d)) + K_xf^2 (2/(4 eta_x) + 1/(4 eta_p) + 1/(4 eta_w))
      + K_dx^2 (1/(4 eta_x) + 1/(4 eta_d)) + K_df^2 (2/(4 eta_d) + 1/(4 eta_p) + 1/(4 eta_w))
      + K_px^2 (1/(4 eta_x) + 1/(4 eta_p)) + K_wx^2 (1/(4 eta_x) + 1/(4 eta_w))  < 1.
    """
    g = dict(PAPER_GAMMAS if gammas is None else gammas)
    ex, ed, ep, ew = eta["x"], eta["d"], eta["p"], eta["w"]

    def q(e):
        return 1.0 / (4.0 * e)

    kxd, kxf, kdf = g["xd"], g["xf"], g["df"]
    terms = {
        "K_xd": kxd ** 2 * (q(ex) + q(ed)),
        "K_xf": kxf ** 2 * (2 * q(ex) + q(ep) + q(ew)),
        "K_dx": kxd ** 2 * (q(ex) + q(ed)),
        "K_df": kdf ** 2 * (2 * q(ed) + q(ep) + q(ew)),
        "K_px": kxf ** 2 * (q(ex) + q(ep)),
        "K_wx": kxf ** 2 * (q(ex) + q(ew)),
    }
    total = float(sum(terms.values()))
    return {"gammas": g, "eta_1": {k: float(v) for k, v in eta.items()},
            "terms": {k: float(v) for k, v in terms.items()}, "sum": total,
            "holds": bool(total < 1.0),
            "eta_from": "eta_i1 = 2 * alpha_i, the LMI decay of V_i = e^T P_i e (V_i' <= "
                        "-2 alpha_i V_i) on the moving part of the box"}
