"""Offline LMI synthesis of the observer gains (MODEL.md §4, §5; docs/synthesis.md).

The PLC never solves an LMI: this module computes gain tables over a small grid of the
scheduling box ``|v_x| <= v_max, |omega| <= omega_max`` that the controller interpolates
bilinearly in ``(v_x, omega)``. ``firmware_model.gains`` wraps the result in a versioned file.

The design, in one paragraph (docs/synthesis.md has the reasons and the measurements). The
estimator is hierarchical in time scale, as the paper's "hierarchical" observers suggest:

1. state observer (fast, alpha_x): the paper's LMI (eq. 33-34) in the symmetric form
   ``P (A - L C) + (A - L C)^T P <= -2 alpha P`` with a common ``P`` over the box, written in
   body-frame coordinates (``lpv.body_state_matrix``), so that theta drops out;
2. disturbance observer (slower, alpha_d): d is a random walk on the rows v_x and omega
   (the rows the encoders measure); its LMI is written for the quasi-static residual map of
   the designed state observer, ``H_d(rho) = -C (A - L_x C)^{-1} E_d``, i.e.
   ``-P L_d H_d - H_d^T L_d^T P <= -2 alpha_d P``;
3. wheel-speed fault observer (slowest, alpha_w): f_w is a random walk (it is what slip looks
   like to the encoders, MODEL.md §7), LMI on the residual map with the state and disturbance
   observers quasi-static;
4. position-sensor fault observer (fast residual filter, alpha_p): a constant GNSS bias is not
   observable (MODEL.md §3), so f_p is not fed back in the fault-free mode; f_p_hat low-passes the
   GNSS residual ``y_p - C_p x_hat - f_p_hat`` and so estimates the part of a fault that the
   model-predicted motion contradicts (a high-pass view of the fault);
5. efficiency observer (MODEL.md §5): linear gain K_eta for ``e_eta' = -K_eta G(u) e_eta``,
   ``G = B_u^+ B_u`` with the regularised pseudo-inverse, over a grid of excited torques.

Every LMI is solved in scaled coordinates (states by typical error sizes, outputs by sensor
noise), with ``P >= I``, a bound on the gain variables and the objective
``mean ||Y_k||_F^2 + w_P ||P||_F^2`` (strictly convex, so the gains are unique and the
committed file is reproducible). Decay rates are relaxed where a track is (nearly) at rest:
there the regularised static friction masks forces and speed-sensor biases.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from firmware_model import lpv
from firmware_model.params import DEFAULT, Params, Vehicle

__all__ = [
    "GENERATOR_VERSION",
    "OBSERVERS",
    "SynthesisError",
    "InfeasibleLMIError",
    "SynthesisSpec",
    "spec_hash",
    "SynthesisResult",
    "grid_axes",
    "bilinear_weights",
    "interpolate_table",
    "sample_points",
    "vy_band",
    "rate_factor",
    "output_scale",
    "disturbance_matrix",
    "state_closed_loop",
    "disturbance_residual_map",
    "wheel_residual_map",
    "composite_closed_loop",
    "efficiency_gain_matrix",
    "small_gain_sum",
    "run_synthesis",
]

#: Bumped whenever the formulation changes the numbers (recorded in the gain file).
GENERATOR_VERSION = "2"

#: Gain sets, in the order they are designed (each uses the ones before it).
OBSERVERS = ("state", "disturbance", "wheel_fault", "position_fault", "efficiency")


class SynthesisError(ValueError):
    """The synthesis could not produce gains for the parameters and spec it was given."""


class InfeasibleLMIError(SynthesisError):
    """An observer's LMI is infeasible: names the observer, the vertex and the solver status."""

    def __init__(self, observer: str, vertex, status: str, detail: str = ""):
        self.observer = observer
        self.vertex = vertex
        self.status = status
        if vertex is None:
            where = "with a common P over the scheduling box (every vertex is feasible alone)"
        elif isinstance(vertex, str):
            where = vertex
        else:
            where = "at vertex (" + ", ".join(f"{k}={v:.4g}" for k, v in vertex.items()) + ")"

        msg = f"{observer} observer: LMI infeasible {where}; solver status {status!r}"
        if detail:
            msg += f"; {detail}"
        super().__init__(msg)


@dataclass(frozen=True)
class SynthesisSpec:
    """Everything the synthesis needs besides the parameter set (hashed into the gain file).

    Defaults are decisions, each explained in docs/synthesis.md.
    """

    #: Scheduling box: |v_x| <= v_max [m/s] (E4 peaks at 1.41 m/s), |omega| <= omega_max [rad/s]
    #: (1 rad/s at 2 m/s is a lateral acceleration of 2 m/s^2, 0.68 gamma_t g).
    v_max: float = 2.0
    omega_max: float = 1.0
    #: Gain-table grid (uniform axes). 9 x 5: with 5 points in v_x the H2 tables interpolated
    #: between v_x = 0 and 1 m/s (where the friction slope changes fastest) leave a mode at
    #: -3e-4 1/s; 9 points keep every sampled interior point stable (docs/synthesis.md).
    n_vx: int = 9
    n_omega: int = 5
    #: LMI samples: the table lattice refined this many times per cell and axis (2: nodes,
    #: edge midpoints and cell centres), plus points where one track moves at one of
    #: ``near_rest_speeds`` [m/s] (the regularised friction changes fastest there).
    refine: int = 2
    near_rest_speeds: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.2)
    #: The state observer's own near-rest speeds. Decision: without the exact track-at-rest
    #: line (0.0), where the lateral-friction Jacobian jumps (sgn v_track); with it Clarabel
    #: stalls and the gains are only reproducible to ~1e-3. The state observer's decay there is
    #: checked a posteriori (``decay_rate_spectral_min`` covers every sample).
    state_near_rest_speeds: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2)
    #: Lateral velocity band: v_y is not a table axis; every LMI holds for v_y in
    #: {-b, 0, b}, b = min(vy_band_factor * M |v_x omega| / (g_L + g_R), vy_max) with
    #: g_S = F0 / (|v_S| + eps) the lateral friction slopes (twice the quasi-static side slip).
    vy_band_factor: float = 2.0
    vy_max: float = 0.3
    #: A track slower than v_observable [m/s] is "at rest": forces on it and biases of its
    #: encoder are masked by the static friction; there the decay rate asked of an observer is
    #: scaled by max(rest_factor, v_track / v_observable).
    v_observable: float = 0.1
    #: Design decay rates [1/s], fastest to slowest (time-scale separation, see the docs).
    alpha_x: float = 1.0
    alpha_d: float = 0.3
    alpha_w: float = 0.1
    alpha_p: float = 2.0
    alpha_eta: float = 0.5
    #: Rest factors of the state, disturbance and wheel-fault observers.
    rest_factor_x: float = 0.25
    rest_factor_d: float = 0.1
    rest_factor_w: float = 0.1
    #: Rows of x on which the disturbance d acts (0-based: 3 = v_x, 4 = v_y, 5 = omega).
    #: Decision: v_x and omega, the rows the encoders measure. The kinematic rows are exact (a
    #: disturbance there cannot be told from a position-sensor fault); a lateral (v_y) force is
    #: only seen through the twice-integrated GNSS position behind the lateral friction
    #: stiffness: with it the disturbance gains grow 50x (max |L_d| 195 vs 3.7 on the 9 x 5
    #: grid) and on a 5 x 5 grid the coupled estimator's slowest moving mode drops from 0.1 to
    #: 0.02 1/s (docs/synthesis.md, section 3.3).
    disturbance_rows: tuple[int, ...] = (3, 5)
    #: Typical error sizes that scale the LMIs: state [m, m, rad, m/s, m/s, rad/s],
    #: disturbance [m/s^2, m/s^2, rad/s^2] (0.1 m/s^2 is 20 N on 200 kg). Output scales come
    #: from the sensor parameters (``output_scale``).
    state_scale: tuple[float, ...] = (0.05, 0.05, 0.01, 0.02, 0.02, 0.02)
    disturbance_scale: tuple[float, ...] = (0.1, 0.1, 0.1)
    #: Bound on ||Y_k||_F of every table node, scaled units (keeps gains finite; an impossible
    #: decay rate then shows as an infeasible LMI rather than as huge gains).
    gain_bound: float = 1.0e3
    #: Weight of ||P||_F^2 in the objective.
    weight_P: float = 1.0e-3
    #: Efficiency observer (MODEL.md §5): regularisation eps_u of the pseudo-inverse and the
    #: smallest torque magnitude [N m] at which eta is updated (below it eta_hat is held).
    eps_u: float = 0.1
    u_min: float = 2.0
    #: Controller model: side-slip force and torque in f and A (MODEL.md §3), and an optional
    #: friction regularisation eps [m/s] for the controller's model (None: the plant's).
    side_slip: bool = True
    eps_friction: float | None = None
    #: Random interior points (fixed seed) on which the report also evaluates the decay rates.
    n_check: int = 400
    check_seed: int = 20250707
    #: Solver: Clarabel, with SCS as fallback when Clarabel fails (not when it proves
    #: infeasibility).
    solver: str = "CLARABEL"
    fallback_solver: str = "SCS"

    def model_vehicle(self, params: Params) -> Vehicle:
        """The vehicle of the controller's model (the plant's, with eps_friction overridden)."""
        veh = params.vehicle
        if self.eps_friction is not None:
            veh = dataclasses.replace(veh, eps_friction=float(self.eps_friction))
        return veh

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SynthesisSpec:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"SynthesisSpec: unknown field(s) {sorted(unknown)!r}")
        kwargs = {}
        for k, v in data.items():
            kwargs[k] = tuple(v) if isinstance(v, list) else v
        return cls(**kwargs)


def spec_hash(spec: SynthesisSpec) -> str:
    """SHA-256 (first 16 hex digits) of the canonical JSON of a spec (as ``params_hash``)."""
    text = json.dumps(spec.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- grid, samples


def grid_axes(spec: SynthesisSpec) -> tuple[np.ndarray, np.ndarray]:
    """The table axes: uniform v_x in [-v_max, v_max] and omega in [-omega_max, omega_max]."""
    if spec.n_vx < 2 or spec.n_omega < 2:
        raise ValueError(f"grid needs >= 2 points per axis, got {spec.n_vx} x {spec.n_omega}")
    return (np.linspace(-spec.v_max, spec.v_max, spec.n_vx),
            np.linspace(-spec.omega_max, spec.omega_max, spec.n_omega))


def _cell(axis: np.ndarray, v: float) -> tuple[int, float]:
    n = len(axis)
    v = min(max(float(v), float(axis[0])), float(axis[-1]))
    i = int(np.searchsorted(axis, v, side="right")) - 1
    i = min(max(i, 0), n - 2)
    t = (v - axis[i]) / (axis[i + 1] - axis[i])
    return i, min(max(t, 0.0), 1.0)


def bilinear_weights(vx_axis, w_axis, v_x: float, omega: float) -> list[tuple[int, int, float]]:
    """Bilinear interpolation weights ``[(i, j, weight)]`` at (v_x, omega), clamped to the box.

    The controller's interpolation: L(v_x, omega) = sum weight * L[i, j] over the four corners
    of the cell (weights that are zero are kept, so there are always four terms).
    """
    i, tx = _cell(vx_axis, v_x)
    j, tw = _cell(w_axis, omega)
    return [(i, j, (1 - tx) * (1 - tw)), (i + 1, j, tx * (1 - tw)),
            (i, j + 1, (1 - tx) * tw), (i + 1, j + 1, tx * tw)]


def interpolate_table(table: np.ndarray, vx_axis, w_axis, v_x: float, omega: float) -> np.ndarray:
    """Bilinear interpolation of ``table[i, j, ...]`` at (v_x, omega), clamped to the box."""
    out = np.zeros(table.shape[2:])
    for i, j, c in bilinear_weights(vx_axis, w_axis, v_x, omega):
        out += c * table[i, j]
    return out


def vy_band(veh: Vehicle, spec: SynthesisSpec, v_x: float, omega: float) -> float:
    """Half-width b of the v_y band at (v_x, omega) (see ``SynthesisSpec.vy_band_factor``)."""
    eps = veh.eps_friction
    g = veh.rolling_force * (1.0 / (abs(v_x - veh.half_B * omega) + eps)
                             + 1.0 / (abs(v_x + veh.half_B * omega) + eps))
    return min(spec.vy_band_factor * veh.M * abs(v_x * omega) / g, spec.vy_max)


def rate_factor(veh: Vehicle, spec: SynthesisSpec, v_x: float, omega: float,
                floor: float) -> float:
    """Scale of the decay rate asked at (v_x, omega): max(floor, min(1, v_track / v_obs))."""
    v_track = min(abs(v_x - veh.half_B * omega), abs(v_x + veh.half_B * omega))
    return max(floor, min(1.0, v_track / spec.v_observable))


def sample_points(veh: Vehicle, spec: SynthesisSpec,
                  near_rest_speeds: tuple[float, ...] | None = None) -> list[tuple[float, float]]:
    """Deterministic (v_x, omega) samples at which the scheduled LMIs are imposed.

    The refined table lattice, plus points where one track moves at each of
    ``near_rest_speeds`` (default ``spec.near_rest_speeds``; both signs) on every lattice
    omega level, inside the box.
    """
    nrs = spec.near_rest_speeds if near_rest_speeds is None else near_rest_speeds
    vxa, wa = grid_axes(spec)
    nv = (len(vxa) - 1) * spec.refine + 1
    nw = (len(wa) - 1) * spec.refine + 1
    lat_v = np.linspace(vxa[0], vxa[-1], nv)
    lat_w = np.linspace(wa[0], wa[-1], nw)
    pts = [(float(v), float(w)) for v in lat_v for w in lat_w]
    for w in lat_w:
        for vt in nrs:
            for s_track in (-1.0, 1.0):      # which track: v_x = v_t -/+ (B/2) omega
                for s_v in ((1.0,) if vt == 0.0 else (1.0, -1.0)):
                    vx = s_v * vt + s_track * veh.half_B * float(w)
                    if abs(vx) <= spec.v_max + 1e-12:
                        pts.append((float(vx), float(w)))
    seen = set()
    out = []
    for p in pts:
        key = (round(p[0], 12), round(p[1], 12))
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def check_points(veh: Vehicle, spec: SynthesisSpec, seed: int | None = None,
                 n: int | None = None) -> list[tuple[float, float, float]]:
    """Random interior points (v_x, v_y, omega), v_y uniform in its band (fixed seed)."""
    rng = np.random.default_rng(spec.check_seed if seed is None else seed)
    out = []
    for _ in range(spec.n_check if n is None else n):
        vx = float(rng.uniform(-spec.v_max, spec.v_max))
        w = float(rng.uniform(-spec.omega_max, spec.omega_max))
        b = vy_band(veh, spec, vx, w)
        out.append((vx, float(rng.uniform(-b, b)), w))
    return out


def _vy_samples(veh, spec, vx, w):
    b = vy_band(veh, spec, vx, w)
    return (0.0,) if b == 0.0 else (-b, 0.0, b)


# ----------------------------------------------------------------------------- model pieces


def output_scale(params: Params) -> np.ndarray:
    """Output scales [m, m, rad, rad/s, rad/s]: GNSS sigmas and the encoder quantisation.

    The wheel-speed scale is one encoder pulse per controller period over sqrt(12) (the
    standard deviation of the quantisation error).
    """
    s = params.sensors
    q = 2.0 * math.pi / (s.encoder_ppr * params.timing.controller_period) / math.sqrt(12.0)
    return np.array([s.gnss_sigma_xy, s.gnss_sigma_xy, s.gnss_sigma_theta, q, q])


def disturbance_matrix(spec: SynthesisSpec) -> np.ndarray:
    """E_d (6 x n_d): d enters x' = f + E_d d on ``spec.disturbance_rows`` (MODEL.md §3)."""
    rows = spec.disturbance_rows
    if not rows or any(r not in (3, 4, 5) for r in rows) or len(set(rows)) != len(rows):
        raise ValueError(f"disturbance_rows must be distinct rows of (3, 4, 5), got {rows!r}")
    E = np.zeros((lpv.N_X, len(rows)))
    for j, r in enumerate(rows):
        E[r, j] = 1.0
    return E


_FW = np.vstack([np.zeros((3, 2)), np.eye(2)])   # F_w embedded in the 5 outputs


def state_closed_loop(veh: Vehicle, L_x: np.ndarray, v_x: float, v_y: float, omega: float,
                      side_slip: bool = True) -> np.ndarray:
    """A_b(rho) - L_x C: the state observer's error dynamics in body coordinates (6 x 6)."""
    return (lpv.body_state_matrix(veh, v_x, v_y, omega, side_slip=side_slip)
            - L_x @ lpv.output_matrix(veh))


def disturbance_residual_map(veh: Vehicle, L_x: np.ndarray, E: np.ndarray, v_x: float,
                             v_y: float, omega: float, side_slip: bool = True) -> np.ndarray:
    """H_d = -C (A_b - L_x C)^{-1} E_d (5 x n_d): steady output residual per unit d error."""
    Acl = state_closed_loop(veh, L_x, v_x, v_y, omega, side_slip)
    return -lpv.output_matrix(veh) @ np.linalg.solve(Acl, E)


def wheel_residual_map(veh: Vehicle, L_x: np.ndarray, L_d: np.ndarray, E: np.ndarray,
                       v_x: float, v_y: float, omega: float,
                       side_slip: bool = True) -> np.ndarray:
    """H_w (5 x 2): steady output residual per unit wheel-fault error, x and d quasi-static.

    With e_d fixed: e_x = (A_b - L_x C)^{-1}(L_x F_w e_w - E e_d); residual
    eps = C e_x + F_w e_w = H_x e_w + H_d e_d with H_x = (I + C (A_b - L_x C)^{-1} L_x) F_w;
    the disturbance observer at rest (L_d eps = 0) gives e_d = -(L_d H_d)^{-1} L_d H_x e_w.
    ``L_d`` is the n_d x 5 block (the rows of d that exist).
    """
    Acl = state_closed_loop(veh, L_x, v_x, v_y, omega, side_slip)
    C = lpv.output_matrix(veh)
    Hx = (np.eye(lpv.N_Y) + C @ np.linalg.solve(Acl, L_x)) @ _FW
    Hd = -C @ np.linalg.solve(Acl, E)
    ed = -np.linalg.solve(L_d @ Hd, L_d @ Hx)
    return Hx + Hd @ ed


def composite_closed_loop(veh: Vehicle, L_x: np.ndarray, L_d: np.ndarray, L_w: np.ndarray,
                          E: np.ndarray, v_x: float, v_y: float, omega: float,
                          side_slip: bool = True) -> np.ndarray:
    """Error dynamics of the interconnected state, disturbance and wheel-fault observers.

    e = [e_x (6); e_d (n_d); e_w (2)], with the output error eps = y - C x_hat - F_w f_w_hat
    shared by all three (MODEL.md §4): e_x' = (A_b - L_x C) e_x + E e_d - L_x F_w e_w,
    e_d' = -L_d (C e_x + F_w e_w), e_w' = -L_w (C e_x + F_w e_w). ``L_d`` is n_d x 5.
    """
    nd = E.shape[1]
    C = lpv.output_matrix(veh)
    n = 6 + nd + 2
    M = np.zeros((n, n))
    M[:6, :6] = state_closed_loop(veh, L_x, v_x, v_y, omega, side_slip)
    M[:6, 6:6 + nd] = E
    M[:6, 6 + nd:] = -L_x @ _FW
    M[6:6 + nd, :6] = -L_d @ C
    M[6:6 + nd, 6 + nd:] = -L_d @ _FW
    M[6 + nd:, :6] = -L_w @ C
    M[6 + nd:, 6 + nd:] = -L_w @ _FW
    return M


def efficiency_gain_matrix(veh: Vehicle, u, eps_u: float) -> np.ndarray:
    """G(u) = B_u^+ B_u, B_u = B diag(u), B_u^+ = (B_u^T B_u + eps_u I)^{-1} B_u^T (MODEL.md §5).

    The efficiency error obeys e_eta' = -K_eta G(u) e_eta for eta_hat' = K_eta B_u^+ e_y.
    """
    Bu = lpv.input_matrix(veh) @ np.diag(np.asarray(u, dtype=float))
    S = Bu.T @ Bu
    return np.linalg.solve(S + eps_u * np.eye(2), S)


# ----------------------------------------------------------------------------- LMI engine


def _sym_basis(n: int) -> list[np.ndarray]:
    out = []
    for i in range(n):
        for j in range(i, n):
            E = np.zeros((n, n))
            E[i, j] = E[j, i] = 1.0
            out.append(E)
    return out


@dataclass
class _LMIProblem:
    """Common-P LMI over samples with gain tables: find P >= I and Y_k (n x m) such that

        He(P A_s - Y(s) C_s) + 2 alpha_s P <= 0   at every sample s,   Y(s) = sum_k w_sk Y_k,

    with ||Y_k||_F <= gain_bound, minimising mean ||Y_k||_F^2 + w_P ||P||_F^2. Written as
    explicit affine maps of one variable vector (cvxpy compiles hundreds of small LMIs this way
    in a fraction of the time it takes for matrix expressions).
    """

    n: int
    m: int
    n_nodes: int
    rows: list = field(default_factory=list)   # (F, f0) blocks, flattened n*n
    tags: list = field(default_factory=list)

    def __post_init__(self):
        self.basis = _sym_basis(self.n)
        self.n_p = len(self.basis)
        self.n_var = self.n_p + self.n_nodes * self.n * self.m

    def y_index(self, k: int, a: int, b: int) -> int:
        return self.n_p + (k * self.n + a) * self.m + b

    def add(self, A: np.ndarray, C: np.ndarray, weights: list[tuple[int, float]],
            alpha: float, tag) -> None:
        n, m = self.n, self.m
        F = np.zeros((n * n, self.n_var))
        for q, Eq in enumerate(self.basis):
            M = Eq @ A
            F[:, q] = (M + M.T + 2.0 * alpha * Eq).ravel()
        for k, c in weights:
            if c == 0.0:
                continue
            for a in range(n):
                for b in range(m):
                    # d/dY_ab of -(Y C + C^T Y^T): -(e_a C_b + C_b^T e_a^T), C_b = row b of C
                    M = np.zeros((n, n))
                    M[a, :] = C[b, :]
                    F[:, self.y_index(k, a, b)] -= c * (M + M.T).ravel()
        self.rows.append(F)
        self.tags.append(tag)

    def solve(self, spec: SynthesisSpec, gain_bound: float, weight_P: float, observer: str,
              solver: str | None = None):
        import cvxpy as cp

        n, m = self.n, self.m
        z = cp.Variable(self.n_var)
        P = sum(z[q] * self.basis[q] for q in range(self.n_p))
        cons = [P >> np.eye(n)]
        for F in self.rows:
            # F is symmetric by construction (each column is a flattened symmetric matrix).
            Ms = cp.reshape(sp.csr_matrix(F) @ z, (n, n), order="C")
            cons.append(Ms << 0)
        ysl = [z[self.n_p + k * n * m:self.n_p + (k + 1) * n * m] for k in range(self.n_nodes)]
        cons += [cp.norm(y, 2) <= gain_bound for y in ysl]
        # ||P||_F^2 = sum over basis of (multiplicity) z_q^2: diagonal 1, off-diagonal 2.
        wq = np.array([1.0 if np.count_nonzero(E) == 1 else 2.0 for E in self.basis])
        obj = (sum(cp.sum_squares(y) for y in ysl) / self.n_nodes
               + weight_P * cp.sum(cp.multiply(wq, cp.square(z[:self.n_p]))))
        prob = cp.Problem(cp.Minimize(obj), cons)
        t0 = time.perf_counter()
        status, used = _solve_with_fallback(prob, spec, solver)
        elapsed = time.perf_counter() - t0
        if status not in ("optimal", "optimal_inaccurate") or z.value is None:
            return None, status, used, elapsed
        zv = np.asarray(z.value, dtype=float)
        Pv = sum(zv[q] * self.basis[q] for q in range(self.n_p))
        Y = zv[self.n_p:].reshape(self.n_nodes, n, m)
        return (Pv, Y), status, used, elapsed


def _solve_with_fallback(prob, spec: SynthesisSpec, solver: str | None):
    import cvxpy as cp

    with warnings.catch_warnings():
        # "Solution may be inaccurate": every LMI is re-checked a posteriori and the shortfall
        # is reported, so the warning only adds noise.
        warnings.simplefilter("ignore", UserWarning)
        return _solve_loop(prob, spec, solver, cp)


def _solve_loop(prob, spec, solver, cp):
    order = [solver] if solver else [spec.solver, spec.fallback_solver]
    status = "not solved"
    used = order[0]
    for name in order:
        used = name
        try:
            if name == "CLARABEL":
                # One thread: deterministic results; tolerances: Clarabel stalls at ~2e-8 on
                # these degenerate-optimum problems, which the a-posteriori checks absorb.
                prob.solve(solver=cp.CLARABEL, max_threads=1, tol_gap_rel=1e-7,
                           tol_gap_abs=1e-7, tol_feas=1e-8)
            elif name == "SCS":
                prob.solve(solver=cp.SCS, max_iters=20000, eps=1e-7)
            else:
                prob.solve(solver=name)
        except cp.error.SolverError as exc:
            status = f"solver error: {exc}"
            continue
        status = str(prob.status)
        # Accept "optimal_inaccurate" (Clarabel's AlmostSolved): the caller checks every LMI
        # a posteriori and reports the shortfall. Fall back only when no answer came.
        if status in ("optimal", "optimal_inaccurate", "infeasible", "unbounded"):
            break
    return status, used


def _pointwise_feasible(A, C, alpha, gain_bound, spec) -> tuple[bool, str]:
    """Is one sample's LMI feasible on its own (own P and Y)?"""
    n, m = A.shape[0], C.shape[0]
    pb = _LMIProblem(n, m, 1)
    pb.add(A, C, [(0, 1.0)], alpha, None)
    res, status, _, _ = pb.solve(spec, gain_bound, 0.0, "pointwise")
    return res is not None, status


def _raise_infeasible(observer, pb_items, status, spec, gain_bound, detail=""):
    """Find the first vertex whose LMI is infeasible alone and raise InfeasibleLMIError."""
    for A, C, alpha, vertex in pb_items:
        ok, st = _pointwise_feasible(A, C, alpha, gain_bound, spec)
        if not ok:
            raise InfeasibleLMIError(observer, vertex, status,
                                     detail or f"alpha={alpha:.4g} 1/s at this vertex: {st}")
    raise InfeasibleLMIError(observer, None, status, detail)


def _decay(P: np.ndarray, Acl: np.ndarray) -> float:
    """Largest alpha with He(P Acl) <= -2 alpha P: -lambda_max(P^-1/2 He(P Acl) P^-1/2)/2."""
    Lc = np.linalg.cholesky(P)
    Li = np.linalg.inv(Lc)
    H = P @ Acl
    H = Li @ (H + H.T) @ Li.T
    return -0.5 * float(np.linalg.eigvalsh(0.5 * (H + H.T)).max())


def _sqrtm(P: np.ndarray) -> np.ndarray:
    ev, V = np.linalg.eigh(P)
    return (V * np.sqrt(ev)) @ V.T


def _spectral(Acl: np.ndarray) -> float:
    return -float(np.linalg.eigvals(Acl).real.max())


# ----------------------------------------------------------------------------- observers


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
    veh = spec.model_vehicle(params)
    ss = spec.side_slip
    vxa, wa = grid_axes(spec)
    samples = sample_points(veh, spec)
    checks = check_points(veh, spec)
    C = lpv.output_matrix(veh)
    Sy = output_scale(params)
    Dx = np.asarray(spec.state_scale, dtype=float)
    if Dx.shape != (6,):
        raise ValueError(f"state_scale must have 6 entries, got {spec.state_scale!r}")
    E = disturbance_matrix(spec)
    nd = E.shape[1]
    if len(spec.disturbance_scale) != 3:
        raise ValueError(f"disturbance_scale needs 3 entries (v_x, v_y, omega rows), got "
                         f"{spec.disturbance_scale!r}")
    Dd = np.array([spec.disturbance_scale[r - 3] for r in spec.disturbance_rows], dtype=float)
    Dw = Sy[3:].copy()
    iSy = 1.0 / Sy
    report: dict = {"observers": {}}

    def interp(T, vx, w):
        return interpolate_table(T, vxa, wa, vx, w)

    # 1. State observer: He(P Ab - Y Cb) + 2 alpha P <= 0, Ab = Dx^-1 A_b Dx, Cb = Sy^-1 C Dx.
    Cb = (iSy[:, None] * C) * Dx[None, :]

    def A_x(vx, vy, w):
        return lpv.body_state_matrix(veh, vx, vy, w, side_slip=ss) / Dx[:, None] * Dx[None, :]

    samples_x = sample_points(veh, spec, spec.state_near_rest_speeds)
    P_x, Lb_x, info = _solve_scheduled("state", 6, 5, veh, spec, samples_x, A_x,
                                       lambda *a: Cb, spec.alpha_x, spec.rest_factor_x)
    L_x = Dx[None, None, :, None] * Lb_x * iSy[None, None, None, :]

    def Acl_x(vx, vy, w):
        Lb = interp(Lb_x, vx, w)
        return A_x(vx, vy, w) - Lb @ Cb

    report["observers"]["state"] = _scheduled_report(
        veh, spec, P_x, samples_x, samples, checks, Acl_x, spec.alpha_x, spec.rest_factor_x,
        info, L_x)

    # 2. Disturbance observer on the quasi-static residual map H_d (scaled: Sy^-1 H_d Dd).
    def H_d(vx, vy, w):
        H = disturbance_residual_map(veh, interp(L_x, vx, w), E, vx, vy, w, ss)
        return (iSy[:, None] * H) * Dd[None, :]

    zero_d = np.zeros((nd, nd))
    P_d, Lb_d, info = _solve_scheduled("disturbance", nd, 5, veh, spec, samples,
                                       lambda *a: zero_d, H_d, spec.alpha_d,
                                       spec.rest_factor_d)
    L_d = Dd[None, None, :, None] * Lb_d * iSy[None, None, None, :]

    def Acl_d(vx, vy, w):
        return -interp(Lb_d, vx, w) @ H_d(vx, vy, w)

    report["observers"]["disturbance"] = _scheduled_report(
        veh, spec, P_d, samples, samples, checks, Acl_d, spec.alpha_d, spec.rest_factor_d,
        info, L_d)

    # 3. Wheel-speed fault observer on H_w (state and disturbance quasi-static).
    def H_w(vx, vy, w):
        H = wheel_residual_map(veh, interp(L_x, vx, w), interp(L_d, vx, w), E, vx, vy, w, ss)
        return (iSy[:, None] * H) * Dw[None, :]

    zero_w = np.zeros((2, 2))
    P_w, Lb_w, info = _solve_scheduled("wheel_fault", 2, 5, veh, spec, samples,
                                       lambda *a: zero_w, H_w, spec.alpha_w,
                                       spec.rest_factor_w)
    L_w = Dw[None, None, :, None] * Lb_w * iSy[None, None, None, :]

    def Acl_w(vx, vy, w):
        return -interp(Lb_w, vx, w) @ H_w(vx, vy, w)

    report["observers"]["wheel_fault"] = _scheduled_report(
        veh, spec, P_w, samples, samples, checks, Acl_w, spec.alpha_w, spec.rest_factor_w,
        info, L_w)

    # 4. Position-sensor fault residual filter: f_p' = L_p (y_p - C_p x_hat - f_p), error
    #    e' = -L_p e: He(P (-L_p)) <= -2 alpha_p P, rotation-invariant (diag(l, l, l_theta)).
    P_p, L_p, info_p = _solve_constant("position_fault", spec, spec.alpha_p,
                                       [np.eye(3)], structure="xy_theta")
    report["observers"]["position_fault"] = _constant_report(P_p, [-L_p], spec.alpha_p,
                                                             info_p, L_p)

    # 5. Efficiency observer: e' = -K G(u) e over the excited torque grid.
    G_list = []
    u_vertices = []
    for uL in (-veh.tau_max, -spec.u_min, spec.u_min, veh.tau_max):
        for uR in (-veh.tau_max, -spec.u_min, spec.u_min, veh.tau_max):
            G_list.append(efficiency_gain_matrix(veh, (uL, uR), spec.eps_u))
            u_vertices.append({"tau_L": uL, "tau_R": uR})
    P_e, K_eta, info_e = _solve_constant("efficiency", spec, spec.alpha_eta, G_list,
                                         structure="full", vertices=u_vertices)
    report["observers"]["efficiency"] = _constant_report(
        P_e, [-K_eta @ G for G in G_list], spec.alpha_eta, info_e, K_eta)

    # Composite of the three coupled observers (frozen-rho spectral margins).
    comp = []
    comp_moving = []
    for vx, w in samples:
        moving = rate_factor(veh, spec, vx, w, 0.0) >= 1.0
        for vy in _vy_samples(veh, spec, vx, w):
            m = _spectral(composite_closed_loop(
                veh, interp(L_x, vx, w), interp(L_d, vx, w), interp(L_w, vx, w), E,
                vx, vy, w, ss))
            comp.append(m)
            if moving:
                comp_moving.append(m)
    comp_c = [_spectral(composite_closed_loop(
        veh, interp(L_x, vx, w), interp(L_d, vx, w), interp(L_w, vx, w), E, vx, vy, w, ss))
        for vx, vy, w in checks]
    h = params.timing.controller_period
    rad = 0.0
    for vx, w in samples:
        for vy in _vy_samples(veh, spec, vx, w):
            M = composite_closed_loop(veh, interp(L_x, vx, w), interp(L_d, vx, w),
                                      interp(L_w, vx, w), E, vx, vy, w, ss)
            rad = max(rad, float(np.abs(np.linalg.eigvals(M)).max()))
    report["composite"] = {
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
    etas = {
        "x": 2.0 * report["observers"]["state"]["decay_rate_moving"],
        "d": 2.0 * report["observers"]["disturbance"]["decay_rate_moving"],
        "p": 2.0 * report["observers"]["position_fault"]["decay_rate"],
        "w": 2.0 * report["observers"]["wheel_fault"]["decay_rate_moving"],
    }
    report["small_gain"] = small_gain_sum(etas)
    # The same sum with the coupling gains of the designed observers, measured in the observers'
    # own Lyapunov norms: K_ij = max over moving samples of ||P_i^1/2 M_ij P_j^-1/2||, M_ij the
    # block of the coupled error dynamics through which e_j drives e_i (scaled coordinates).
    Dz = np.concatenate([Dx, Dd, Dw])
    blocks = {"x": slice(0, 6), "d": slice(6, 6 + nd), "w": slice(6 + nd, 8 + nd)}
    Ps = {"x": P_x, "d": P_d, "w": P_w}
    half = {k: _sqrtm(v) for k, v in Ps.items()}
    ihalf = {k: np.linalg.inv(v) for k, v in half.items()}
    K = {"xd": 0.0, "dx": 0.0, "xf": 0.0, "wx": 0.0, "df": 0.0}
    pairs = {"xd": ("x", "d"), "dx": ("d", "x"), "xf": ("x", "w"), "wx": ("w", "x"),
             "df": ("d", "w")}
    for vx, w in samples:
        if rate_factor(veh, spec, vx, w, 0.0) < 1.0:
            continue
        for vy in _vy_samples(veh, spec, vx, w):
            M = composite_closed_loop(veh, interp(L_x, vx, w), interp(L_d, vx, w),
                                      interp(L_w, vx, w), E, vx, vy, w, ss)
            Ms = M / Dz[:, None] * Dz[None, :]
            for key, (i, j) in pairs.items():
                blk = half[i] @ Ms[blocks[i], blocks[j]] @ ihalf[j]
                K[key] = max(K[key], float(np.linalg.norm(blk, 2)))
    Cps = (iSy[:3, None] * C[:3]) * Dx[None, :]
    K["px"] = float(np.linalg.norm(_sqrtm(P_p) @ (-L_p @ Cps) @ ihalf["x"], 2))
    design = small_gain_sum(etas, {"xd": max(K["xd"], K["dx"]),
                                   "xf": max(K["xf"], K["wx"], K["px"]), "df": K["df"]})
    design["coupling_gains"] = K
    design["note"] = ("paper eq. 46 with the designed couplings (largest of each pair); the "
                      "disturbance and wheel-fault observers are integrators with no decay of "
                      "their own, so the small-gain argument cannot certify them: stability "
                      "rests on the time-scale separation (composite eigenvalues)")
    report["small_gain_design"] = design
    report["samples"] = {"n_points": len(samples), "n_check_points": len(checks),
                         "vy_samples": "{-b, 0, b}"}
    report["synthesis_time_s"] = round(time.perf_counter() - t_start, 3)

    Lx_t = L_x
    Ld_full = np.zeros((len(vxa), len(wa), 6, 5))
    for j, r in enumerate(spec.disturbance_rows):
        Ld_full[:, :, r, :] = L_d[:, :, j, :]
    tables = {"L_x": Lx_t, "L_d": Ld_full, "L_w": L_w}
    constants = {"L_p": L_p, "K_eta": K_eta}
    lyap = {"P_x": P_x, "P_d": P_d, "P_w": P_w, "P_p": P_p, "P_eta": P_e}
    return SynthesisResult(vxa, wa, tables, constants, lyap, report)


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
