"""Replay test bench: vectors recorded from the Python executor, replayed on the PLC.

``record_vectors(prog, rows)`` runs the executor (``firmware_model.fixed.executor
.compile_program(prog, mode)``) over a sequence of process-image input rows and keeps every
output and the OVERFLOW bit of every cycle. ``testbench_pou`` turns them into a PROGRAM (IEC)
or FUNCTION_BLOCK (SCL) ``TB_<controller>`` that runs one cycle per call, compares every
output with the recorded one and counts ``Mismatches``; ``CyclesRun`` and ``Done`` tell its
progress. The closed-loop E3 recording of the controllers' inputs lives in ``hil.sim.vectors``
(codegen does not import hil).

Fixed point: every output is compared bit for bit (``<>``). REAL profile (``"real32"``):
IEC 61131-3 does not fix how REAL expressions round, so a REAL output counts as a mismatch
only when ``NOT (ABS(out - exp) <= TOL_ABS + TOL_REL * ABS(exp))``, with a tolerance per
output (``Tolerance``, written into the bench as constants) from ``real_tolerances``: the
largest deviation that random rounding of every REAL operation (each result rounded to one of
its two float32 neighbours, at random: the CESTAC / Verrou model of "another compiler's
float32") produces up to the end of each ``TOL_WINDOW``-cycle window, times a safety
factor (``TOL_ABS`` is an array, one entry per window); the PLC Coder default
(1e-5 relative, 1e-4 of the output's declared range) where that analysis gives no finite
figure. BOOL outputs and OVERFLOW stay bit for bit. docs/codegen.md, "The REAL test bench's
tolerance", gives the model and the figures.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from codegen.emitter import ArrayType, FbType, IrEmitter, Pou, Section, Var, real_literal
from firmware_model.fixed.executor import compile_program
from firmware_model.fixed.ir import Program

__all__ = ["Vectors", "record_vectors", "testbench_pou", "TB_DB_SUFFIX", "vector_bytes",
           "Tolerance", "real_tolerances", "default_tolerance", "TOLERANCE_METHODS",
           "RR_SAMPLES", "RR_FACTOR", "TOL_REL_DERIVED", "TOL_WINDOW", "DEFAULT_REL",
           "DEFAULT_RANGE"]

TB_DB_SUFFIX = "_Vectors"

#: The absolute tolerance is stated per window of this many cycles (0.5 s at 10 ms): a
#: rounding difference grows as the states carry it, so early cycles get tight bounds.
TOL_WINDOW = 50
#: Random-rounding runs of the REAL program per recording (``real_tolerances``).
RR_SAMPLES = 8
#: The tolerance is this many times the largest deviation the runs produce.
RR_FACTOR = 8.0
#: The relative part of a derived tolerance: 4 u = 2**-22 (u = 2**-24, float32's unit
#: roundoff), one rounding of the last operation on each side with a factor 2 to spare.
TOL_REL_DERIVED = 2.0**-22
#: The PLC Coder default where no analysis applies: 1e-5 relative and 1e-4 of the range.
DEFAULT_REL = 1e-5
DEFAULT_RANGE = 1e-4
#: ``record_vectors(..., tolerance=)``: "derived" (random rounding; an output without a
#: finite figure gets the default) or "default" (the PLC Coder figures for every output).
TOLERANCE_METHODS = ("derived", "default")


@dataclass(frozen=True)
class Tolerance:
    """How far a REAL output may be from the recorded one at cycle t: a mismatch is
    ``NOT (|out - exp| <= abs[t // window] + rel * |exp|)`` (a NaN is a mismatch too)."""

    #: the absolute part, one per window of ``window`` cycles (the last one also covers
    #: any later cycle)
    abs: tuple[float, ...]
    rel: float
    #: "derived" (random-rounding analysis) or "default" (PLC Coder's figures)
    source: str
    #: per window: the largest |deviation| the random-rounding runs produced up to its
    #: end (derived only)
    spread: tuple[float, ...] = ()
    window: int = TOL_WINDOW

    def abs_at(self, t: int) -> float:
        return self.abs[min(t // self.window, len(self.abs) - 1)]

    def bound(self, exp: float, t: int = 0) -> float:
        return self.abs_at(t) + self.rel * abs(exp)

    def exceeded(self, out: float, exp: float, t: int = 0) -> bool:
        return not abs(out - exp) <= self.bound(exp, t)

    def describe(self) -> str:
        if self.source == "derived":
            return (f"derived per {self.window}-cycle window: {RR_FACTOR:g} x the largest "
                    f"deviation of {RR_SAMPLES} random-rounding runs up to the window's end "
                    f"(largest deviation {min(self.spread):.3g} .. {max(self.spread):.3g})")
        return f"PLC Coder default: {DEFAULT_RANGE:g} x the declared range"


@dataclass
class Vectors:
    """Inputs (raw process image rows) and the executor's outputs of N cycles; for the REAL
    profile, each output's ``Tolerance`` (None: compared bit for bit, BOOL outputs)."""

    inputs: list[list[int]]
    outputs: list[list]
    overflow: list[bool]
    mode: str = "fixed"
    tolerances: list[Tolerance | None] | None = None
    #: what the random-rounding runs showed beside the spreads: cycles where a run's BOOL
    #: output or OVERFLOW differed from the recording (another compiler may differ there)
    analysis: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.inputs)


def record_vectors(prog: Program, rows: Iterable[Sequence[int]], mode: str = "fixed",
                   tolerance: str = "derived", seed: int = 0) -> Vectors:
    """Run the executor from power-on over ``rows`` (process-image inputs in
    ``prog.inputs`` order; 0/1 for BOOL inputs) and record every output of every cycle.
    In ``"real32"`` mode also each REAL output's tolerance (``real_tolerances``; ``seed``
    seeds its random rounding)."""
    if tolerance not in TOLERANCE_METHODS:
        raise ValueError(f"unknown tolerance method {tolerance!r}; expected one of "
                         f"{TOLERANCE_METHODS!r}")
    exe = compile_program(prog, mode)
    exe.reset()
    ins, outs, ovs = [], [], []
    for row in rows:
        row = [int(v) for v in row]
        if len(row) != len(prog.inputs):
            raise ValueError(f"an input row has {len(row)} values, the program "
                             f"{prog.name!r} has {len(prog.inputs)} inputs")
        o = exe.step(row)
        ins.append(row)
        outs.append([bool(v) if n.is_bool else v for v, (_, n, _) in zip(o, prog.outputs)])
        ovs.append(any(exe.F))
    vec = Vectors(ins, outs, ovs, mode)
    if mode == "real32" and ins:
        vec.tolerances, vec.analysis = real_tolerances(prog, vec, tolerance, seed=seed)
    return vec


def default_tolerance(node, cycles: int = 1) -> Tolerance:
    """The PLC Coder default of one REAL output: 1e-5 relative, 1e-4 of its declared range
    (the same in every window of a ``cycles``-cycle recording)."""
    t = node.type
    windows = max(1, -(-cycles // TOL_WINDOW))
    return Tolerance((DEFAULT_RANGE * (t.real_hi - t.real_lo),) * windows, DEFAULT_REL,
                     "default")


_F32 = struct.Struct("f")


def _random_rounding(rnd: random.Random):
    """A float32 rounding that returns either float32 neighbour of an inexact x, each with
    probability 1/2 (an exact x is returned as it is): the random rounding of CESTAC
    (Vignes) and Verrou, standing for any compiler whose REAL results are faithful."""
    pack, unpack, coin = _F32.pack, _F32.unpack, rnd.random

    def r32(x: float) -> float:
        y = unpack(pack(x))[0]
        if y == x or coin() < 0.5:
            return y
        if y == 0.0:
            return math.copysign(2.0**-149, x)
        m, e = math.frexp(y)
        ulp = math.ldexp(1.0, e - 24)
        if abs(m) == 0.5 and abs(x) < abs(y):
            ulp *= 0.5  # below a power of two the spacing halves
        z = y + ulp if x > y else y - ulp
        return unpack(pack(z))[0] if math.isfinite(z) else y
    return r32


def real_tolerances(prog: Program, vec: Vectors, method: str = "derived",
                    samples: int = RR_SAMPLES, factor: float = RR_FACTOR, seed: int = 0
                    ) -> tuple[list[Tolerance | None], dict]:
    """Each output's tolerance for the REAL bench of ``vec`` (a ``"real32"`` recording),
    and what the analysis saw.

    ``"derived"``: the program is run ``samples`` times over the recorded inputs, from
    power-on, with every float32 rounding of the executor replaced by random rounding
    (``_random_rounding``; run s is seeded with ``seed * 1000 + s``). For output k and
    window w (cycles ``w * TOL_WINDOW`` ..), ``spread_k[w]`` is the largest
    ``|y_s(t) - y(t)|`` over the runs s and the cycles t up to the window's end (so it
    never decreases), and the tolerance is ``abs[w] = factor * spread_k[w]``,
    ``rel = TOL_REL_DERIVED``. An output whose spread is not finite (a run overflowed) gets
    the default instead. BOOL outputs get None (bit for bit); cycles where a run's BOOL
    output or OVERFLOW differed are counted in the returned dict (``bool_flips``,
    ``overflow_flips``), as is ``spread``."""
    if method not in TOLERANCE_METHODS:
        raise ValueError(f"unknown tolerance method {method!r}; expected one of "
                         f"{TOLERANCE_METHODS!r}")
    outs = [n for _, n, _ in prog.outputs]
    cycles = len(vec.inputs)
    if method == "default":
        return [None if n.is_bool else default_tolerance(n, cycles) for n in outs], \
            {"method": method}
    per_cycle = np.zeros((cycles, len(outs)))
    bool_flips = [0] * len(outs)
    overflow_flips = 0
    ref = np.asarray([[float(v) for v in row] for row in vec.outputs])
    for s in range(samples):
        exe = compile_program(prog, "real32")
        glb = exe._step.__globals__
        if "_r32" not in glb:  # pragma: no cover - the executor's real32 rounding moved
            raise RuntimeError("the executor's real32 step has no _r32 rounding to replace")
        glb["_r32"] = _random_rounding(random.Random(seed * 1000 + s))
        exe.reset()
        got = np.empty_like(ref)
        for t, row in enumerate(vec.inputs):
            got[t] = exe.step(row)
            if bool(any(exe.F)) != vec.overflow[t]:
                overflow_flips += 1
        with np.errstate(invalid="ignore"):
            dev = np.nan_to_num(np.abs(got - ref), nan=math.inf)
        for k, n in enumerate(outs):
            if n.is_bool:
                bool_flips[k] += int(np.count_nonzero(dev[:, k]))
        per_cycle = np.maximum(per_cycle, dev)
    envelope = np.maximum.accumulate(per_cycle, axis=0)   # the largest deviation so far
    ends = [min(cycles, (w + 1) * TOL_WINDOW) - 1 for w in range(-(-cycles // TOL_WINDOW))]
    spread = [tuple(float(envelope[e, k]) for e in ends) for k in range(len(outs))]
    tols: list[Tolerance | None] = []
    for k, n in enumerate(outs):
        if n.is_bool:
            tols.append(None)
        elif all(math.isfinite(x) for x in spread[k]):
            tols.append(Tolerance(tuple(factor * x for x in spread[k]), TOL_REL_DERIVED,
                                  "derived", spread[k]))
        else:
            tols.append(default_tolerance(n, cycles))
    info = {"method": method, "samples": samples, "factor": factor, "seed": seed,
            "spread": spread, "bool_flips": bool_flips, "overflow_flips": overflow_flips}
    return tols, info


def vector_bytes(prog: Program, cycles: int) -> int:
    """The data-block memory of ``cycles`` recorded cycles: every input, every expected
    output and the expected OVERFLOW, one element each per cycle; DInt and Real take 4
    bytes, a Bool one (an array element of an optimized S7 data block). On a REAL target
    also the tolerance constants: one Real per REAL output and window of ``TOL_WINDOW``
    cycles, its TOL_REL and TOL_WINDOW."""
    signals = [n for n in prog.inputs] + [n for _, n, _ in prog.outputs]
    per = sum(1 if n.is_bool else 4 for n in signals) + 1
    tol = 0
    if getattr(prog.target, "real", False) and cycles > 0:
        reals = sum(1 for _, n, _ in prog.outputs if not n.is_bool)
        tol = reals * 4 * (-(-cycles // TOL_WINDOW) + 1) + 4
    return cycles * per + tol


def _lit(v, t: str) -> str:
    if t == "BOOL":
        return "TRUE" if v else "FALSE"
    if t == "REAL":
        return real_literal(float(v))
    return str(int(v))


def _tol_literal(x: float) -> str:
    """A REAL literal not below x (rounded up to float32: the bench never gets tighter
    than the tolerance it states)."""
    f = np.float32(x)
    if float(f) < x:
        f = np.nextafter(f, np.float32(np.inf))
    return real_literal(float(f))


# long function: writes one POU's text top to bottom, declarations then body, in the
# order the PLC engineer reads it
def testbench_pou(em: IrEmitter, vec: Vectors, kind: str = "program") -> tuple[Pou, list[Var]]:
    """The test bench POU and its vector arrays and tolerance constants (the caller puts
    them in the POU as ``VAR CONSTANT`` or in a global data block)."""
    sx = em.sx
    L = sx.local
    names = em.pnames
    tb = names["(tb)"]
    db = tb + TB_DB_SUFFIX
    n = len(vec)
    if n < 1:
        raise ValueError("a test bench needs at least one cycle")
    ins, outs = em.io()
    tols = _bench_tolerances(em, vec)
    windows = -(-n // TOL_WINDOW)
    arrays: list[Var] = []
    for k, (name, t) in enumerate(ins):
        arrays.append(Var(f"IN_{name}", ArrayType(0, n - 1, t),
                          [_lit(r[k], t) for r in vec.inputs], f"input {name} per cycle"))
    for k, (name, t) in enumerate(outs):
        arrays.append(Var(f"EXP_{name}", ArrayType(0, n - 1, t),
                          [_lit(r[k], t) for r in vec.outputs],
                          f"expected {name} per cycle (Python executor)"))
    arrays.append(Var("EXP_OVERFLOW", ArrayType(0, n - 1, "BOOL"),
                      [_lit(v, "BOOL") for v in vec.overflow], "expected OVERFLOW per cycle"))
    if any(t is not None for t in tols):
        arrays.append(Var("TOL_WINDOW", "DINT", str(TOL_WINDOW),
                          "cycles per entry of the TOL_ABS_ arrays"))
    for (name, _), tol in zip(outs, tols):
        if tol is not None:
            vals = [tol.abs_at(w * TOL_WINDOW) for w in range(windows)]
            arrays.append(Var(f"TOL_ABS_{name}", ArrayType(0, windows - 1, "REAL"),
                              [_tol_literal(v) for v in vals],
                              f"{name}: absolute tolerance of cycles w*TOL_WINDOW .. "
                              f"(w+1)*TOL_WINDOW-1; {tol.describe()}"))
            arrays.append(Var(f"TOL_REL_{name}", "REAL", _tol_literal(tol.rel),
                              f"{name}: relative tolerance (times |expected|): 4 float32 "
                              f"rounding units" if tol.source == "derived" else
                              f"{name}: relative tolerance (times |expected|): PLC Coder's "
                              f"default"))
    ctrl = L("Ctrl")
    cyc = L("CyclesRun")
    body = [sx.comment(f"one recorded cycle per call; {n} cycles"), f"IF NOT {L('Done')} THEN"]
    ind = sx.indent
    args = [f"{name} := {sx.global_var(db, 'IN_' + name)}[{cyc}]" for name, _ in ins]
    body.append(f"{ind}{ctrl}(")
    for k, a in enumerate(args):
        body.append(f"{ind * 2}{a}{',' if k < len(args) - 1 else ');'}")
    mismatch = [f"{ind * 2}{L('Mismatches')} := {L('Mismatches')} + 1;",
                f"{ind * 2}IF {L('FirstMismatch')} < 0 THEN",
                f"{ind * 3}{L('FirstMismatch')} := {cyc};",
                f"{ind * 2}END_IF;"]
    for k, ((name, _), tol) in enumerate(zip(outs + [("OVERFLOW", "BOOL")], tols + [None])):
        exp = f"{sx.global_var(db, 'EXP_' + name)}[{cyc}]"
        if tol is None:
            body += [f"{ind}IF {ctrl}.{name} <> {exp} THEN", *mismatch, f"{ind}END_IF;"]
            continue
        dev, bnd = L("Dev"), L("Bound")
        win = f"{cyc} / {sx.global_var(db, 'TOL_WINDOW')}"
        body += [ind + sx.comment(f"{name}: |out - exp| <= TOL_ABS_{name}[cycle / TOL_WINDOW]"
                                  f" + TOL_REL_{name} * |exp| (NOT <=: a NaN is a mismatch)"),
                 f"{ind}{dev} := {sx.call('ABS', [('IN', f'{ctrl}.{name} - {exp}')])};",
                 f"{ind}{bnd} := {sx.global_var(db, 'TOL_ABS_' + name)}[{win}] + "
                 f"{sx.global_var(db, 'TOL_REL_' + name)} * "
                 f"{sx.call('ABS', [('IN', exp)])};",
                 f"{ind}IF NOT ({dev} <= {bnd}) THEN", *mismatch, f"{ind}END_IF;",
                 f"{ind}IF {dev} > {L('MaxDeviation')} THEN",
                 f"{ind * 2}{L('MaxDeviation')} := {dev};",
                 f"{ind * 2}{L('MaxDeviationOutput')} := {k + 1};",
                 f"{ind * 2}{L('MaxDeviationCycle')} := {cyc};",
                 f"{ind}END_IF;",
                 f"{ind}IF {bnd} > 0.0 THEN",
                 f"{ind * 2}IF {dev} / {bnd} > {L('MaxDeviationShare')} THEN",
                 f"{ind * 3}{L('MaxDeviationShare')} := {dev} / {bnd};",
                 f"{ind * 2}END_IF;",
                 f"{ind}END_IF;"]
    body += [f"{ind}{cyc} := {cyc} + 1;",
             f"{ind}{L('Done')} := {cyc} >= {n};",
             "END_IF;"]
    real = any(t is not None for t in tols)
    mode = ("REAL profile: REAL outputs compared within the tolerance TOL_ABS_<output> + "
            "TOL_REL_<output> * |expected| (IEC 61131-3 does not fix REAL rounding), BOOL "
            "outputs and OVERFLOW bit for bit; MaxDeviation is the largest |output - "
            "expected|" if real else "fixed point: every output compared bit for bit")
    hdr = em.header(f"{'PROGRAM' if kind == 'program' else 'FUNCTION_BLOCK'} {tb}: replay "
                    f"test bench of {names['(top)']}",
                    doc=f"Replays {n} cycles recorded from the Python executor (from power-on) "
                        f"and compares every output and OVERFLOW; {mode}. Result: Mismatches "
                        f"= 0 when Done.",
                    extra=())
    result = [
        Var("Mismatches", "DINT", "0", "outputs that differed from the recording"),
        Var("CyclesRun", "DINT", "0", "cycles replayed so far"),
        Var("Done", "BOOL", "FALSE", f"TRUE after {n} cycles"),
        Var("FirstMismatch", "DINT", "-1", "first cycle with a difference (-1: none)"),
    ]
    if real:
        which = ", ".join(f"{k + 1} {name}" for k, ((name, _), tol) in
                          enumerate(zip(outs, tols)) if tol is not None)
        result += [
            Var("MaxDeviation", "REAL", "0.0", "largest |output - expected| of a REAL output"),
            Var("MaxDeviationOutput", "DINT", "0", f"which output it was (0: none; {which})"),
            Var("MaxDeviationCycle", "DINT", "-1", "the cycle it was in (-1: none)"),
            Var("MaxDeviationShare", "REAL", "0.0",
                "largest |output - expected| / tolerance (1.0: at the bound)"),
        ]
    work = [Var("Ctrl", FbType(names["(top)"]), comment="the controller")]
    if real:
        work += [Var("Dev", "REAL", "0.0", "|output - expected| of the output compared"),
                 Var("Bound", "REAL", "0.0", "its tolerance at this cycle")]
    secs = [Section("output" if kind != "program" else "var", result), Section("var", work)]
    if kind == "program":
        secs = [Section("var", secs[0].vars + secs[1].vars)]
    pou = Pou(kind, tb, hdr, secs, body, role="testbench", uses=[names["(top)"]])
    return pou, arrays


def _bench_tolerances(em: IrEmitter, vec: Vectors) -> list[Tolerance | None]:
    """Per output of ``em.io()``: its Tolerance, or None for a bit-for-bit comparison (every
    output of the fixed-point profile, BOOL outputs). A REAL recording without tolerances
    (built by hand) gets the PLC Coder default."""
    _, outs = em.io()
    if vec.mode != "real32" or not em.real:
        return [None] * len(outs)
    tols = vec.tolerances
    nodes = [n for _, n, _ in em.p.outputs]
    if tols is None:
        tols = [None if n.is_bool else default_tolerance(n, len(vec)) for n in nodes]
    return [None if t == "BOOL" else tol for (_, t), tol in zip(outs, tols)]
