"""The truth plant: a tracked vehicle that is not the paper's design model (docs/model.md,
"The truth plant"; ``--plant truth``).

The paper's model (``hil.sim.plant``, MODEL.md §2) stays the design model: the LPV model, the
observers and the gains come from it. This plant is what the controllers are tested against. It
adds what a skid-steered mining vehicle has and the design model lacks:

* **turning resistance** (Wong, *Theory of Ground Vehicles*, 4th ed., §7.2, lateral resistance
  uniformly distributed over the contact length): the lateral force and the resisting moment of
  both tracks from the offset of the instantaneous centre of rotation,
  ``F_y = -mu_l W u`` and ``M_r = mu_t(R) W L/4 (1 - u^2)`` with ``u = 2 v_y / (L |omega|)``
  clipped to [-1, 1]; the coefficient of lateral resistance falls with the turning radius
  (Kitano and Kuma's empirical fit, as Wong gives it): ``mu_t = mu_max / (0.925 + 0.15 R/B)``;
* **traction saturation** with a shear-stress law: the drive force per track is at most
  ``mu_p W/2``, and the slip follows the hyperbolic (Kondner) law ``f = z / (1 + z)``,
  ``z = i L / K``, of the force ratio ``f`` (``i = (K/L) f / (1 - f)``), signed by ``F sgn(v)``:
  driving forwards or backwards the wheel turns faster than the ground moves, braking slower;
* **rolling resistance with static friction** per track (a Karnopp stick band): below
  breakaway the vehicle does not creep; also in yaw at standstill;
* **motors** with a torque-speed envelope (current limit ``tau_max``, rated power ``P_max``,
  the voltage line to the no-load speed ``Omega_0``), a first-order torque lag ``T_m``, the
  efficiency ``eta`` of a degraded motor on its torque, and the drivetrain inertia ``J`` (the
  wheels' and rotors' inertia, as added mass and added yaw inertia);
* optional **ground variation**: patches of another adhesion, and a slope (scenario data).

State ``[X, Y, theta, v_x, v_y, omega, phi_L, phi_R, tau_L, tau_R]``; ``x`` is the first eight
(the state of ``hil.sim.plant``, which sensors and traces read), ``tau_*`` the torques the
motors actually deliver. One model function written over ``hil.sim.shapes`` serves one scenario
(:class:`TruthPlant`) and a batch (:class:`BatchedTruthPlant`), the same bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.errors import UserError
from firmware_model.params import DEFAULT, Params, Vehicle
from hil.sim.plant import drive_command
from hil.sim.shapes import ARRAY, SCALAR, rk4, scalar_form

__all__ = ["Patch", "Ground", "TruthParams", "TRUTH", "TruthPlant", "BatchedTruthPlant",
           "truth_forces", "steady_turn", "envelope"]

N_FULL = 10


@dataclass(frozen=True)
class Patch:
    """A rectangle of the ground [m] (world frame) where adhesion, lateral resistance and
    rolling resistance are ``mu_scale`` times the nominal ones."""

    x0: float
    x1: float
    y0: float
    y1: float
    mu_scale: float


@dataclass(frozen=True)
class Ground:
    """Ground variation, scenario data (docs/model.md, "Ground")."""

    #: Grade [rad] along world +X (the vehicle climbs driving towards +X).
    slope_x: float = 0.0
    patches: tuple[Patch, ...] = ()

    @classmethod
    def from_dict(cls, d: dict, where: str = "ground") -> Ground:
        if not isinstance(d, dict):
            raise UserError(f"{where}: expected a table, got {type(d).__name__}")
        unknown = set(d) - {"slope_x", "patches"}
        if unknown:
            raise UserError(f"{where}: unknown key(s) {sorted(unknown)}")
        slope = _number(d.get("slope_x", 0.0), f"{where}.slope_x", -0.35, 0.35)
        patches = []
        for j, p in enumerate(d.get("patches", ())):
            w = f"{where}.patches[{j}]"
            if not isinstance(p, dict) or set(p) != {"x0", "x1", "y0", "y1", "mu_scale"}:
                raise UserError(f"{w}: expected x0, x1, y0, y1, mu_scale")
            vals = [_number(p[k], f"{w}.{k}", -1e4, 1e4) for k in ("x0", "x1", "y0", "y1")]
            if not (vals[0] < vals[1] and vals[2] < vals[3]):
                raise UserError(f"{w}: needs x0 < x1 and y0 < y1")
            patches.append(Patch(*vals, _number(p["mu_scale"], f"{w}.mu_scale", 0.05, 2.0)))
        return cls(slope, tuple(patches))

    def to_dict(self) -> dict:
        return {"slope_x": self.slope_x,
                "patches": [{"x0": p.x0, "x1": p.x1, "y0": p.y0, "y1": p.y1,
                             "mu_scale": p.mu_scale} for p in self.patches]}


def _number(v, where, lo, hi) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise UserError(f"{where}: expected a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise UserError(f"{where}: {v} is outside [{lo}, {hi}]")
    return float(v)


@dataclass(frozen=True)
class TruthParams:
    """The truth plant's own parameters; mass, geometry and the torque limit come from
    ``Params.vehicle``. Sources and reasons: docs/model.md, "The truth plant"."""

    #: Peak adhesion coefficient of a track (dry compacted mine floor / gravel; Wong Table 2.3
    #: gives 0.55-0.9 for tracks on firm ground).
    mu_peak: float = 0.7
    #: Shear deformation modulus K of the hyperbolic slip law [m]: with it the ~300 N per track
    #: of the E1 circle gives a slip of ~0.02, inside the paper's 0.01-0.03 (MODEL.md §2).
    K_shear: float = 0.05
    #: Largest slip (a spinning track).
    slip_max: float = 0.9
    #: Rolling resistance coefficient (Wong: 0.03-0.08 for tracks on firm ground).
    f_roll: float = 0.06
    #: Breakaway coefficient: static friction, 1.5 x rolling.
    f_static: float = 0.09
    #: Stick band [m/s] and [rad/s], and the hold time constant [s] of the Karnopp model.
    v_stick: float = 0.005
    w_stick: float = 0.005
    T_stick: float = 0.01
    #: Coefficient of lateral resistance mu_max (Wong: 0.5-0.7 on firm ground) for sliding
    #: sideways, and the Kitano-Kuma maximum of the turning-resistance coefficient.
    mu_lateral: float = 0.5
    #: Regularisation of the lateral and yaw friction signs [m/s], [rad/s] (RK4 at 1 ms: the
    #: friction stiffness stays below 2.78 / h).
    eps_lateral: float = 0.01
    eps_yaw: float = 0.002
    #: Motor: rated power per motor [W], no-load wheel speed [rad/s], torque lag [s],
    #: drivetrain inertia at the wheel per side [kg m^2] (rotor 2e-4 kg m^2 x gear 10^2).
    P_max: float = 1000.0
    omega_0: float = 80.0
    tau_stall: float = 100.0
    T_motor: float = 0.02
    J_drive: float = 0.02
    ground: Ground = field(default_factory=Ground)


TRUTH = TruthParams()


# long function: one model function for both shapes (hil.sim.shapes); its constants and the
# per-track and body terms read as docs/model.md §10 does, split only at the track
def _truth_terms(veh: Vehicle, tp: TruthParams, ops=SCALAR):
    """The truth model's right-hand side (docs/model.md, "The truth plant"), one function for
    both shapes: ``f(*state10, c_L, c_R, eta_L, eta_R)`` with the held torque commands (within
    +-tau_max) and efficiencies -> the 10 derivatives; with ``forces=True`` also a dict of the
    named terms (for tests and plots)."""
    where, clip, absf, sqrt, cos, sin = ops.where, ops.clip, ops.abs, ops.sqrt, ops.cos, ops.sin
    M = veh.M
    g = veh.g
    r = veh.r
    hB = veh.half_B
    L = veh.L
    B = veh.B
    W = M * g
    Wt = 0.5 * W                                 # normal load per track
    Mj = tp.J_drive / (r * r)                    # drivetrain inertia as mass per side
    inv_Mx = 1.0 / (M + 2.0 * Mj)
    inv_M = 1.0 / M
    I_eff = veh.I + 2.0 * Mj * hB * hB           # yaw inertia with the drivetrain's
    inv_I = 1.0 / I_eff
    M_side = 0.5 * M + Mj                        # a track's share in the stick band
    inv_r = 1.0 / r
    K_L = tp.K_shear / L
    den_min = K_L / tp.slip_max                  # 1 - f below which the slip is slip_max
    s_max = tp.slip_max
    R_roll = tp.f_roll * Wt
    R_static = tp.f_static * Wt
    v_st, w_st = tp.v_stick, tp.w_stick
    inv_Ts = 1.0 / tp.T_stick
    mu_l = tp.mu_lateral
    eps_l, eps_w = tp.eps_lateral, tp.eps_yaw
    WL4 = W * L / 4.0
    tau_max = veh.tau_max
    P_max, om0, t_st = tp.P_max, tp.omega_0, tp.tau_stall
    inv_Tm = 1.0 / tp.T_motor
    F_peak = tp.mu_peak * Wt
    inv_F_peak = 1.0 / F_peak
    sin_a = math.sin(tp.ground.slope_x)
    Wg = W * sin_a
    patches = tuple(tp.ground.patches)

    def track(tau, v, c, e, mu_k, inv_Fmax):
        """One track: drive force with traction saturation, slip, wheel speed, rolling and
        static resistance, and its motor's torque rate. Returns (G, R, Omega, dtau, slip)."""
        Fmax = F_peak * mu_k
        G = tau * inv_r
        G = clip(G, -Fmax, Fmax)                 # traction saturation
        fr = absf(G) * inv_Fmax
        den = 1.0 - fr
        den = where(den > den_min, den, den_min)
        i = K_L * fr / den                       # hyperbolic shear law, inverted
        i = where(i > s_max, s_max, i)
        i = where(G * v >= 0.0, i, -i)           # F sgn(v): driving fwd or back, braking
        Om = v * inv_r / (1.0 - i)
        # rolling resistance with a stick band (Karnopp): opposes v, or holds the track
        av = absf(v)
        hold = G + M_side * inv_Ts * v
        R_k = R_roll * mu_k
        push = where(av < v_st, hold, v)
        R = where(push > 0.0, -R_k, R_k)
        R = where((av < v_st) & (absf(hold) <= R_static * mu_k), -hold, R)
        # the motor: a lag towards the command within the torque-speed envelope, times eta
        aO = absf(Om)
        lim = t_st * (1.0 - aO / om0)            # the voltage line
        lim = where(lim < 0.0, 0.0, where(lim > tau_max, tau_max, lim))
        lim = where(aO * lim > P_max, P_max / where(aO > 0.0, aO, 1.0), lim)  # rated power
        lim = where(c * Om > 0.0, lim, tau_max)  # braking: the current limit only
        dtau = (e * clip(c, -lim, lim) - tau) * inv_Tm
        return G, R, Om, dtau, i

    def terms(X, Y, th, vx, vy, w, pL, pR, tL, tR, cL, cR, eL, eR, forces=False):
        mu_k = 1.0
        inv_Fmax = inv_F_peak
        if patches:
            for p in patches:
                inside = (X >= p.x0) & (X < p.x1) & (Y >= p.y0) & (Y < p.y1)
                mu_k = where(inside, p.mu_scale, mu_k)
            inv_Fmax = inv_F_peak / mu_k
        c = cos(th)
        s = sin(th)
        vL = vx - hB * w
        vR = vx + hB * w
        GL, RfL, OmL, dtL, iL = track(tL, vL, cL, eL, mu_k, inv_Fmax)
        GR, RfR, OmR, dtR, iR = track(tR, vR, cR, eR, mu_k, inv_Fmax)
        # lateral and turning resistance (Wong, Kitano-Kuma)
        aw = absf(w)
        u = 2.0 * vy / (L * aw + eps_l)
        u = where(u > 1.0, 1.0, where(u < -1.0, -1.0, u))
        F_lat = -(mu_l * mu_k) * W * u
        v = sqrt(vx * vx + vy * vy)
        mu_t = (mu_l * mu_k) * B * aw / (0.925 * B * aw + 0.15 * v + 1e-12)
        M_turn = -mu_t * WL4 * (1.0 - u * u) * w / (aw + eps_w)
        M_long = hB * ((GR + RfR) - (GL + RfL))
        # yaw stick at standstill: the tracks hold the vehicle against a moment below breakaway
        M_hold = M_long + I_eff * inv_Ts * w
        M_break = (mu_l * mu_k) / 0.925 * WL4
        stuck_w = (aw < w_st) & (v < v_st) & (absf(M_hold) <= M_break)
        M_z = where(stuck_w, -M_hold, M_turn)
        Fgx = -Wg * c                            # the slope along world X, in the body frame
        Fgy = Wg * s
        dvx = (GL + GR + RfL + RfR + Fgx + M * vy * w) * inv_Mx
        dvy = (F_lat + Fgy) * inv_M - vx * w
        dw = (M_long + M_z) * inv_I
        deriv = (vx * c - vy * s, vx * s + vy * c, w, dvx, dvy, dw, OmL, OmR, dtL, dtR)
        if not forces:
            return deriv
        return deriv, {"G_L": GL, "G_R": GR, "slip_L": iL, "slip_R": iR, "Omega_L": OmL,
                  "Omega_R": OmR, "Rf_L": RfL, "Rf_R": RfR, "F_lat": F_lat, "M_z": M_z,
                  "M_long": M_long, "mu_t": mu_t, "u": u, "Fg_x": Fgx, "Fg_y": Fgy}

    return terms


_truth_terms_scalar = scalar_form(_truth_terms)


def truth_forces(veh: Vehicle, tp: TruthParams, state, commands=(0.0, 0.0),
                 eta=(1.0, 1.0)) -> dict:
    """The named terms of the truth model at one 10-state (floats), for tests and plots."""
    s = [float(v) for v in state]
    d, forces = _truth_terms_scalar(veh, tp)(*s, *commands, *eta, forces=True)
    return {**forces, "deriv": d}


class TruthPlant:
    """The truth plant for one scenario (floats), RK4 at ``params.timing.plant_step``.

    The interface of ``hil.sim.plant.Plant``: ``x`` (the 8-state the sensors read),
    ``step_command(tau_L, tau_R, eta_L, eta_R, n)`` (commands held for n steps, returns the
    torques the motors deliver at the end), ``slip``, ``wheel_speeds()``, ``last_tau_eff``.
    """

    ops = SCALAR
    _model = staticmethod(_truth_terms_scalar)
    kind = "truth"

    def __init__(self, params: Params = DEFAULT, x0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                 truth: TruthParams = TRUTH):
        self.params = params
        self.truth = truth
        self.veh = params.vehicle
        self.h = params.timing.plant_step
        self._rhs = self._model(self.veh, truth, self.ops)
        x0 = list(x0) + [0.0] * (N_FULL - len(x0))
        self.s = self._initial(x0)
        self.t = 0.0
        self._held = (0.0, 0.0, 1.0, 1.0)

    @staticmethod
    def _initial(x0):
        return [float(v) for v in x0]

    @property
    def x(self) -> list:
        return self.s[:8]

    @property
    def state(self) -> np.ndarray:
        return np.array(self.x)

    #: a command or efficiency as this shape holds it
    _value = staticmethod(float)

    def step_command(self, tau_L, tau_R, eta_L, eta_R, n: int):
        """Hold the commands (NaN -> 0, within +-tau_max: the drive's current limit,
        ``hil.sim.plant.drive_command``) and the efficiencies for n steps; returns the
        delivered torques (tau_L, tau_R) at the end."""
        v, lim = self._value, self.veh.tau_max
        self._held = (drive_command(v(tau_L), lim, self.ops),
                      drive_command(v(tau_R), lim, self.ops), v(eta_L), v(eta_R))
        self.s = rk4(self._rhs, self.s, self.h, n, self._held)
        self.t += n * self.h
        return self.last_tau_eff

    @property
    def last_tau_eff(self):
        return (self.s[8], self.s[9])

    def forces(self) -> dict:
        """The named terms at the current state and held commands."""
        return self._rhs(*self.s, *self._held, forces=True)[1]

    @property
    def slip(self):
        f = self.forces()
        return (f["slip_L"], f["slip_R"])

    def wheel_speeds(self):
        f = self.forces()
        return (f["Omega_L"], f["Omega_R"])


class BatchedTruthPlant(TruthPlant):
    """:class:`TruthPlant` for B scenarios in lockstep: ``x0`` (B, 8), commands (B,); the same
    right-hand side over arrays, bit-identical to B scalar plants (tests/test_truth.py)."""

    ops = ARRAY
    _model = staticmethod(_truth_terms)

    def __init__(self, params: Params, x0: np.ndarray, truth: TruthParams = TRUTH):
        x0 = np.asarray(x0, dtype=np.float64)
        pad = np.zeros((x0.shape[0], N_FULL - x0.shape[1]))
        super().__init__(params, list(np.concatenate([x0, pad], axis=1).T), truth)

    @staticmethod
    def _initial(x0):
        return [np.array(v, dtype=np.float64) for v in x0]

    @staticmethod
    def _value(v):
        return np.asarray(v, dtype=float)


# -- steady turns and the vehicle's envelope ------------------------------------------------------
def steady_turn(v: float, R: float, params: Params = DEFAULT, truth: TruthParams = TRUTH,
                eta=(1.0, 1.0)) -> dict:
    """The steady circle at forward speed ``v`` [m/s] and radius ``R`` [m] (``math.inf``:
    straight; R > 0 turns left), found by solving the truth model's balance of forces for the
    side-slip velocity and the two delivered torques; with the envelope check per motor at
    efficiency ``eta``. Returns tau_L, tau_R [N m], v_y, Omega_L/R, the slips, the turning
    moment M_z and ``feasible`` (every torque within its motor's envelope and the traction)."""
    from scipy.optimize import fsolve  # lazy: scipy is heavy and only the envelope needs it

    veh = params.vehicle
    w = 0.0 if math.isinf(R) else v / R
    terms = _truth_terms_scalar(veh, truth, SCALAR)

    def balance(z):
        vy, tL, tR = z
        d = terms(0.0, 0.0, 0.0, v, vy, w, 0.0, 0.0, tL, tR, 0.0, 0.0, 1.0, 1.0)
        return [d[3] * veh.M, d[4] * veh.M, d[5] * veh.I]

    base = truth.f_roll * 0.5 * veh.M * veh.g * veh.r
    z, _, _, _ = fsolve(balance, [0.0, base, base], full_output=True, xtol=1e-12)
    vy, tL, tR = (float(a) for a in z)
    _, f = terms(0.0, 0.0, 0.0, v, vy, w, 0.0, 0.0, tL, tR, 0.0, 0.0, 1.0, 1.0, forces=True)
    resid = max(abs(a) for a in balance(z))
    lims = [motor_limit(f[f"Omega_{s}"], t, params, truth) * e
            for s, t, e in (("L", tL, eta[0]), ("R", tR, eta[1]))]
    traction = truth.mu_peak * 0.5 * veh.M * veh.g * veh.r
    feasible = bool(resid < 1e-6
                    and abs(tL) <= min(lims[0], traction) and abs(tR) <= min(lims[1], traction))
    return {"v": v, "R": R, "omega": w, "v_y": vy, "tau_L": tL, "tau_R": tR,
            "Omega_L": f["Omega_L"], "Omega_R": f["Omega_R"], "slip_L": f["slip_L"],
            "slip_R": f["slip_R"], "M_z": f["M_z"], "mu_t": f["mu_t"], "limit_L": lims[0],
            "limit_R": lims[1], "traction_limit": traction, "feasible": feasible,
            "residual": resid}


def motor_limit(Omega: float, tau: float, params: Params = DEFAULT,
                truth: TruthParams = TRUTH) -> float:
    """The torque magnitude a healthy motor can deliver at wheel speed ``Omega`` in the
    direction of ``tau``: tau_max braking; motoring min(tau_max, the voltage line, P/|Omega|)."""
    tau_max = params.vehicle.tau_max
    if tau * Omega <= 0.0:
        return tau_max
    a = abs(Omega)
    lim = min(tau_max, max(0.0, truth.tau_stall * (1.0 - a / truth.omega_0)))
    return min(lim, truth.P_max / a) if a * lim > truth.P_max else lim


def envelope(params: Params = DEFAULT, truth: TruthParams = TRUTH, eta=(1.0, 1.0),
             radii=(2.0, 5.0, 10.0, 20.0, math.inf)) -> dict:
    """The vehicle's envelope at motor efficiencies ``eta``: per radius (left turns; a right
    turn swaps the motors) the top steady speed and the turn rate there, found by bisection on
    :func:`steady_turn`'s feasibility."""
    rows = []
    for R in radii:
        lo, hi = 0.0, 6.0
        if not steady_turn(0.05, R, params, truth, eta)["feasible"]:
            rows.append({"R": R, "v_max": 0.0, "omega_max": 0.0})
            continue
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if steady_turn(mid, R, params, truth, eta)["feasible"]:
                lo = mid
            else:
                hi = mid
        rows.append({"R": R, "v_max": lo, "omega_max": 0.0 if math.isinf(R) else lo / R})
    return {"eta": list(eta), "rows": rows}
