"""Batched execution: many fixed-point controllers and plants in lockstep over numpy arrays.

* :class:`BatchedProgram`: a numpy back end for the fixed-point IR. ``compile`` writes one
  function whose body is the program's schedule node by node, as ``firmware_model.fixed.
  executor`` does, but every value is an ``int64`` array over a batch dimension (BOOL: a
  ``bool`` array). The integer semantics of ``firmware_model.fixed.ir`` are kept exactly:
  scaling down truncates toward zero (``(x + ((x >> 63) & (D - 1))) >> k``, which equals
  ``trunc(x / 2**k)``), DIV truncates toward zero, SQRT is the exact integer square root (float
  guess and a +-1 correction: exact for operands < 2**52), saturation sites clamp and latch
  ``F[site]`` per batch element. Every intermediate is proven to lie in the DINT range, so
  int64 never overflows. Bit-identical to the executor (``tests/test_batch.py``).
* :func:`run_batch`: the closed loop of ``hil.runner.run`` for B scenarios at once: the plant
  integrated by a vectorised RK4 (the same floating-point operations in the same order as
  ``hil.plant``, so the same bits), the sensors and fault injection per scenario (scalar, with
  each scenario's own random streams), one batched controller scan per period.
"""

from __future__ import annotations

import numpy as np

from firmware_model.fixed.ir import Node, Op, Program, known_sign, scale
from firmware_model.params import DEFAULT, Params
from hil.metrics import settling_time

__all__ = ["BatchedProgram", "BatchedFixedController", "run_batch", "BatchResult"]

_PYREL = {"lt": "<", "le": "<=", "gt": ">", "ge": ">=", "eq": "==", "ne": "!="}


def _v(n: Node) -> str:
    return f"v{n.id}"


def _trunc_shift(x: str, k: int, sign: int) -> str:
    """``trunc(x / 2**k)`` over an int64 array (``ir.scale(x, -k)``)."""
    if sign > 0:
        return f"({x} >> {k})"
    if sign < 0:
        return f"(-((-{x}) >> {k}))"
    return f"(({x} + (({x} >> 63) & {(1 << k) - 1})) >> {k})"


class _NpEmitter:
    def __init__(self, prog: Program):
        self.p = prog
        self.lines: list[str] = []

    def emit(self, s: str) -> None:
        self.lines.append("    " + s)

    def scaled(self, n: Node, q: int) -> str:
        """Node n brought to frac q (``ir.scale``): constants as exact literals, a known sign
        (``ir.known_sign``) as a plain arithmetic shift, else the two's-complement form of
        truncation toward zero, ``(x + ((x >> 63) & (2**k - 1))) >> k``."""
        if n.op is Op.CONST and not n.is_bool:
            v = scale(n.attrs["value"], q - n.type.frac)
            return str(v) if v >= 0 else f"({v})"
        name = _v(n)
        if n.is_bool:
            return name
        d = q - n.type.frac
        if d == 0:
            return name
        if d > 0:
            return f"({name} * {1 << d})"
        return _trunc_shift(name, -d, known_sign(n.type))

    def site(self, n: Node, v: str, lo, hi) -> None:
        self.emit(f"F[{n.site}] |= ({v} > {hi}) | ({v} < {lo})")
        self.emit(f"{v} = _min(_max({v}, {lo}), {hi})")

    def node(self, n: Node) -> None:
        op = n.op
        v = _v(n)
        q = 0 if n.is_bool else n.type.frac
        a = n.args
        if op is Op.CONST:
            val = n.attrs["value"]
            self.emit(f"{v} = {'_TRUE' if val else '_FALSE'}" if n.is_bool else f"{v} = {val}")
        elif op is Op.INPUT:
            k = self.p.inputs.index(n)
            self.emit(f"{v} = I[{k}] != 0" if n.is_bool else f"{v} = I[{k}]")
        elif op is Op.STATE:
            self.emit(f"{v} = S[{n.attrs['state'].index}]")
        elif op in (Op.ADD, Op.SUB):
            sym = "+" if op is Op.ADD else "-"
            self.emit(f"{v} = {self.scaled(a[0], q)} {sym} {self.scaled(a[1], q)}")
        elif op is Op.NEG:
            self.emit(f"{v} = -{self.scaled(a[0], q)}")
        elif op is Op.ABS:
            self.emit(f"{v} = _abs({self.scaled(a[0], q)})")
        elif op is Op.MUL:
            sa, sb = n.attrs["pre"]
            x = self.scaled(a[0], a[0].type.frac - sa)
            y = self.scaled(a[1], a[1].type.frac - sb)
            post = n.attrs["post"]
            if post:
                self.emit(f"t = {x} * {y}")
                sign = known_sign(a[0].type) * known_sign(a[1].type)
                self.emit(f"{v} = {_trunc_shift('t', post, sign)}")
            else:
                self.emit(f"{v} = {x} * {y}")
        elif op is Op.DIV:
            m, k = n.attrs["num"], n.attrs["den"]
            self.emit(f"tx = {self.scaled(a[0], a[0].type.frac + m)}")
            self.emit(f"ty = {self.scaled(a[1], a[1].type.frac - k)}")
            self.emit("tq = _abs(tx) // _abs(ty)")
            self.emit(f"{v} = _where((tx ^ ty) >= 0, tq, -tq)")
        elif op is Op.SQRT:
            self.emit(f"{v} = _isqrt({self.scaled(a[0], a[0].type.frac + n.attrs['pre'])})")
        elif op in (Op.MIN, Op.MAX):
            f = "_min" if op is Op.MIN else "_max"
            self.emit(f"{v} = {f}({self.scaled(a[0], q)}, {self.scaled(a[1], q)})")
        elif op is Op.LIMIT:
            lo, hi = n.attrs["bounds"]
            self.emit(f"{v} = _min(_max({self.scaled(a[0], q)}, {lo}), {hi})")
        elif op is Op.SEL:
            self.emit(f"{v} = _where({_v(a[0])}, {self.scaled(a[2], q)}, "
                      f"{self.scaled(a[1], q)})")
        elif op is Op.CMP:
            cq = n.attrs["q"]
            self.emit(f"{v} = _asarr({self.scaled(a[0], cq)} {_PYREL[n.attrs['rel']]} "
                      f"{self.scaled(a[1], cq)})")
        elif op is Op.AND:
            self.emit(f"{v} = _and({_v(a[0])}, {_v(a[1])})")
        elif op is Op.OR:
            self.emit(f"{v} = _or({_v(a[0])}, {_v(a[1])})")
        elif op is Op.NOT:
            self.emit(f"{v} = _not({_v(a[0])})")
        elif op is Op.CAST:
            if "pre_limit" in n.attrs:
                lo, hi = n.attrs["pre_limit"]
                self.emit(f"t = {_v(a[0])}")
                self.site(n, "t", lo, hi)
                self.emit(f"{v} = t * {1 << (q - a[0].type.frac)}")
                return
            self.emit(f"{v} = {self.scaled(a[0], q)}")
        elif op is Op.LOOKUP:
            self.emit(f"{v} = TAB_{n.attrs['table'].name}[{_v(a[0])}]")
        elif op is Op.B2I:
            self.emit(f"{v} = _asarr({_v(a[0])}).astype(_int64)")
        else:  # pragma: no cover
            raise NotImplementedError(op)
        if n.site is not None:
            self.site(n, v, n.type.lo, n.type.hi)

    def source(self) -> str:
        p = self.p
        for n in p.nodes:
            self.node(n)
        for st in p.states:
            self.emit(f"S[{st.index}] = _bc({_v(st.next)})")
        for k, (_, n, _) in enumerate(p.outputs):
            self.emit(f"O[{k}] = _bc({_v(n)})")
        self.emit("return O")
        head = [f"# generated by hil.batch: program {p.name!r}, numpy int64 over a batch",
                "def step(I):"]
        return "\n".join(head + self.lines) + "\n"


def _isqrt(x):
    x = np.asarray(x, dtype=np.int64)
    y = np.floor(np.sqrt(x.astype(np.float64))).astype(np.int64)
    y = np.where(y * y > x, y - 1, y)
    y = np.where((y + 1) * (y + 1) <= x, y + 1, y)
    return y


class BatchedProgram:
    """A program compiled to a numpy step over a batch of ``size`` independent instances.

    ``step(I)``: ``I`` an int64 array (n_inputs, size) in ``prog.inputs`` order (0/1 for
    BOOL); returns the output list (arrays of ``size``). ``S``, ``F`` (bool, n_sites x size)
    and ``O`` as in the executor.
    """

    def __init__(self, prog: Program, size: int):
        self.prog = prog
        self.size = int(size)
        self.source = _NpEmitter(prog).source()
        B = self.size
        self.S: list = [None] * len(prog.states)
        self.F = np.zeros((len(prog.sites), B), dtype=bool)
        self.O: list = [None] * len(prog.outputs)
        env = {
            "S": self.S, "F": self.F, "O": self.O, "_int64": np.int64,
            "_TRUE": np.True_, "_FALSE": np.False_, "_abs": np.abs,
            "_where": np.where, "_min": np.minimum, "_max": np.maximum, "_and": np.logical_and,
            "_or": np.logical_or, "_not": np.logical_not, "_asarr": np.asarray,
            "_isqrt": _isqrt, "_bc": lambda x, _B=B: np.broadcast_to(x, (_B,)).copy()
            if np.ndim(x) == 0 or np.shape(x)[0] != _B else x,
        }
        for tab in prog.tables:
            env[f"TAB_{tab.name}"] = np.asarray(tab.values, dtype=np.int64)
        exec(compile(self.source, f"<tmv-ftc batch {prog.name}>", "exec"), env)  # noqa: S102
        self._step = env["step"]
        self.reset()

    def reset(self) -> None:
        B = self.size
        for st in self.prog.states:
            if st.type.is_bool:
                self.S[st.index] = np.full(B, bool(st.init))
            else:
                self.S[st.index] = np.full(B, st.init, dtype=np.int64)
        self.F[:] = False

    def step(self, inputs):
        return self._step(np.asarray(inputs, dtype=np.int64))


class BatchedFixedController:
    """B fixed-point controllers of one program (``<name>-fixed``) in lockstep, with the
    input stage (float to raw process image) of ``FixedPointController`` vectorised
    (``hil.batch_io.BatchedInputStage``)."""

    def __init__(self, name: str, size: int, params: Params = DEFAULT):
        from firmware_model.controllers import make_controller
        from hil.batch_io import BatchedInputStage

        base = name.removesuffix("-fixed")
        self.template = make_controller(f"{base}-fixed", params)
        self.name = f"{base}-fixed"
        self.params = params
        self.program = self.template.program
        self.exe = BatchedProgram(self.program, size)
        self.stage = BatchedInputStage(self.template.counts_to_speed(1), size)
        self._fr = [2.0 ** -n.type.frac for _, n, _ in self.program.outputs]
        self._outputs = {nm: j for j, (nm, _, _) in enumerate(self.program.outputs)}

    def reset(self) -> None:
        self.exe.reset()
        self.stage.reset()

    def step(self, values, valid, ref_x, ref_y) -> np.ndarray:
        """Measurements (5, B) with their validity (5, B) and the reference points (B,), as
        ``hil.batch_io.BatchedSensors`` gives them -> torques (B, 2)."""
        O = self.exe.step(self.stage.image(values, valid, ref_x, ref_y))
        return np.stack([O[0] * self._fr[0], O[1] * self._fr[1]], axis=1)

    def output(self, name: str) -> np.ndarray:
        j = self._outputs[name]
        return self.exe.O[j] * self._fr[j]

    def saturated(self) -> np.ndarray:
        return self.exe.F.any(axis=0)

    def saturations(self) -> list[list[str]]:
        """Per instance, the names of the latched sites (``FixedPointController.saturations``)."""
        from firmware_model.programs.controller import site_label

        F = self.exe.F
        return [[site_label(n) for n in self.program.sites if F[n.site, j]]
                for j in range(self.exe.size)]


# -- the batched plant (bit-identical to hil.plant.Plant) ------------------------------------
class BatchedPlant:
    def __init__(self, params: Params, x0: np.ndarray):
        veh = params.vehicle
        self.veh = veh
        self.h = params.timing.plant_step
        self.x = [np.array(x0[:, i], dtype=np.float64) for i in range(8)]
        self.slip_den = veh.k_slip * 0.5 * veh.M * veh.g

    def _slip(self, force):
        th = force / self.slip_den
        m = self.veh.slip_max
        return np.maximum(-m, np.minimum(m, th))

    def advance(self, tL, tR, n: int) -> None:
        veh = self.veh
        M, I, hB = veh.M, veh.I, veh.half_B
        eps, F0 = veh.eps_friction, veh.rolling_force
        L_over = veh.L / (2.0 * veh.gamma_t * veh.g)
        half_L = 0.5 * veh.L
        F_c = veh.gamma_t * M * veh.g
        r = veh.r
        inv_M, inv_I = 1.0 / M, 1.0 / I
        F_dx = (tL + tR) * veh.force_per_torque
        tau_d = (tR - tL) * veh.yaw_per_torque
        thL = self._slip(tL * veh.force_per_torque)
        thR = self._slip(tR * veh.force_per_torque)
        kL = 1.0 / (r * (1.0 - thL))
        kR = 1.0 / (r * (1.0 - thR))
        cos, sin, sqrt, absf, where = np.cos, np.sin, np.sqrt, np.abs, np.where

        def f(X, Y, th, vx, vy, w):
            c = cos(th)
            s = sin(th)
            vL = vx - hB * w
            vR = vx + hB * w
            gL = F0 / (absf(vL) + eps)
            gR = F0 / (absf(vR) + eps)
            big = (vx >= eps) | (vx <= -eps)
            vxs = where(big, vx, 1.0)
            v = sqrt(vx * vx + vy * vy)
            F_l = where(big, absf(w) * M * v * vy / vxs, 0.0)
            D = L_over * w * vy * v / vxs
            out = (D > half_L) | (D < -half_L)        # as hil.plant: the side-slip bound
            Dc = where(D > 0.0, half_L, -half_L)
            D = where(out, Dc, D)
            F_l = where(out & big, where((w > 0.0) == (Dc > 0.0), F_c, -F_c), F_l)
            tau_s = where(big, F_l * D, 0.0)
            dvx = inv_M * (F_dx - (gL * vL + gR * vR)) + vy * w
            dvy = inv_M * (F_l - (gL + gR) * vy) - vx * w
            dw = inv_I * (tau_d - hB * (gR * vR - gL * vL) - tau_s)
            return (vx * c - vy * s, vx * s + vy * c, w, dvx, dvy, dw, vL * kL, vR * kR)

        h = self.h
        h2 = 0.5 * h
        h6 = h / 6.0
        X, Y, th, vx, vy, w, pL, pR = self.x
        for _ in range(n):
            a = f(X, Y, th, vx, vy, w)
            b = f(X + h2 * a[0], Y + h2 * a[1], th + h2 * a[2], vx + h2 * a[3],
                  vy + h2 * a[4], w + h2 * a[5])
            c = f(X + h2 * b[0], Y + h2 * b[1], th + h2 * b[2], vx + h2 * b[3],
                  vy + h2 * b[4], w + h2 * b[5])
            d = f(X + h * c[0], Y + h * c[1], th + h * c[2], vx + h * c[3],
                  vy + h * c[4], w + h * c[5])
            X = X + h6 * (a[0] + 2.0 * (b[0] + c[0]) + d[0])
            Y = Y + h6 * (a[1] + 2.0 * (b[1] + c[1]) + d[1])
            th = th + h6 * (a[2] + 2.0 * (b[2] + c[2]) + d[2])
            vx = vx + h6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3])
            vy = vy + h6 * (a[4] + 2.0 * (b[4] + c[4]) + d[4])
            w = w + h6 * (a[5] + 2.0 * (b[5] + c[5]) + d[5])
            pL = pL + h6 * (a[6] + 2.0 * (b[6] + c[6]) + d[6])
            pR = pR + h6 * (a[7] + 2.0 * (b[7] + c[7]) + d[7])
        self.x = [X, Y, th, vx, vy, w, pL, pR]


class BatchResult:
    """What ``run_batch`` returns: the time grid, the errors (N, B), the traces if recorded,
    per scenario the metrics, whether a saturation bit latched and the sites' names (as
    ``FixedPointController.saturations``)."""

    def __init__(self, t, state, tau_cmd, e, eh, metrics, saturated, saturations):
        self.t, self.state, self.tau_cmd, self.e, self.eh = t, state, tau_cmd, e, eh
        self.metrics = metrics
        self.saturated = saturated
        self.saturations = saturations


def run_batch(scenarios, controller: str, seeds, params: Params = DEFAULT,
              duration: float | None = None, record: bool = False,
              observer=None) -> BatchResult:
    """``hil.runner.run`` for every scenario at once (a fixed-point controller). With
    ``record``: the full state and torque traces (N, B, .); always the position and heading
    errors (N, B) and each scenario's metrics (as ``hil.metrics.tracking_metrics``).
    ``observer(k, ctrl, u, x)``, if given, is called after each scan with the step index, the
    :class:`BatchedFixedController` (its outputs), the torque commands (B, 2) and the plant
    state of that scan (B, 8): reductions over a long run without recording the traces."""
    from hil.batch_io import BatchedReference, BatchedSensors, batched_eta
    from hil.runner import steady_window

    scenarios = list(scenarios)
    B = len(scenarios)
    T = params.timing.controller_period
    n_sub = params.timing.substeps
    dur = [s.duration if duration is None else duration for s in scenarios]
    if len(set(dur)) != 1:
        raise ValueError("a batch runs scenarios of one duration")
    N = int(round(dur[0] / T)) + 1
    ctrl = BatchedFixedController(controller, B, params)
    ctrl.reset()
    faults = [s.faults_for(ctrl.name) for s in scenarios]
    sensors = BatchedSensors(params, faults, [s.channel_scales(params) for s in scenarios],
                             seeds, N)
    refs = BatchedReference([s.trajectory for s in scenarios], N, T)
    eta = batched_eta(faults, N, T)
    x0 = np.array([(*s.initial_pose, 0.0, 0.0, 0.0, 0.0, 0.0) for s in scenarios], dtype=float)
    plant = BatchedPlant(params, x0)
    lim = params.vehicle.tau_max
    e = np.empty((N, B))
    eh = np.empty((N, B))
    state = np.empty((N, B, 8)) if record else None
    tau = np.empty((N, B, 2)) if record else None
    two_pi = 2 * np.pi
    with np.errstate(all="ignore"):   # a diverging scenario goes NaN; the others are unharmed
        for k in range(N):
            X = plant.x
            values, valid = sensors.sample(k, X)
            xr, yr, hr = refs.at(k)
            e[k] = np.hypot(X[0] - xr, X[1] - yr)
            eh[k] = (X[2] - hr + np.pi) % two_pi - np.pi
            u = ctrl.step(values, valid, xr, yr)
            if record or observer is not None:
                rows = np.stack(X, axis=1)
                if record:
                    state[k] = rows
                    tau[k] = u
                if observer is not None:
                    observer(k, ctrl, u, rows)
            uL = np.where(np.isnan(u[:, 0]), 0.0, u[:, 0])
            uR = np.where(np.isnan(u[:, 1]), 0.0, u[:, 1])
            uL = np.where(uL > lim, lim, np.where(uL < -lim, -lim, uL))
            uR = np.where(uR > lim, lim, np.where(uR < -lim, -lim, uR))
            plant.advance(eta[k, :, 0] * uL, eta[k, :, 1] * uR, n_sub)
    t = np.arange(N) * T
    metrics = []
    for j, s in enumerate(scenarios):
        w = steady_window(s.window, float(t[-1]))
        m = (t >= w[0] - 1e-9) & (t <= w[1] + 1e-9)
        ej = e[:, j]
        metrics.append({
            "max_pos_err_ss_m": float(np.max(ej[m])),
            "rms_pos_err_ss_m": float(np.sqrt(np.mean(ej[m] ** 2))),
            "max_heading_err_ss_rad": float(np.max(np.abs(eh[m, j]))),
            "settling_time_s": settling_time(t, ej),
            "max_pos_err_m": float(np.max(ej)),
            "window_s": list(w)})
    return BatchResult(t, state, tau, e, eh, metrics, ctrl.saturated(), ctrl.saturations())
