"""The PLC's process image, as every fixed-point controller program declares it.

All numeric values are DINT with a binary scaling (real = raw / 2**q), as PLC fixed-point code
usually does; the table is also what the generated ST documents in the top-level FB.

=============  ======  ===========  ===============================================
input          q       range        meaning
=============  ======  ===========  ===============================================
GNSS_X/Y       20      +-1000 m     GNSS position [m] (1/1048576 m, about 1 um)
GNSS_THETA     28      +-pi         GNSS heading [rad] in [-pi, pi)
ENC_L/R        0       +-1000       encoder pulses counted over the last scan
REF_X/Y        20      +-1000 m     reference point of this scan [m]
VALID_*        BOOL                 a new, present sample of X, Y, THETA, L, R
=============  ======  ===========  ===============================================

=============  ======  ===============================================
output         q       meaning
=============  ======  ===============================================
TAU_L/R        16      motor torque command [N m], within +-tau_max
STATUS         0       status word (bits per program; bit 0: estimator running)
diagnostics    varies  estimates (x_hat, eta_hat ...), see the program
=============  ======  ===============================================

The input stage (``InputStage``) is the one place where float sensor values become
integers: a NaN or infinite value cannot be an integer and is rejected (the channel is
reported not valid this scan and counted); a value beyond the declared range is clamped and
counted. Inside the program every input is a saturation site as well (an out-of-range DINT
written into the process image by other code is clamped and latches the overflow flag).
``BatchedInputStage`` is the same stage for B controller instances over numpy arrays, the same
bits (``rint`` is round-half-even like Python's ``round``; ``tests/test_batch_io.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_model.fixed.dsl import ProgramBuilder, Sig, select

__all__ = ["INPUTS", "InputSpec", "declare_inputs", "ProcessInputs", "InputStage",
           "BatchedInputStage", "latch"]

POS_Q = 20
THETA_Q = 28
POS_RANGE = 1000.0
ENC_RANGE = 1000


@dataclass(frozen=True)
class InputSpec:
    name: str
    q: int
    lo: float
    hi: float
    unit: str
    doc: str


INPUTS = (
    InputSpec("GNSS_X", POS_Q, -POS_RANGE, POS_RANGE, "m", "GNSS position X"),
    InputSpec("GNSS_Y", POS_Q, -POS_RANGE, POS_RANGE, "m", "GNSS position Y"),
    InputSpec("GNSS_THETA", THETA_Q, -math.pi, math.pi, "rad", "GNSS heading"),
    InputSpec("ENC_L", 0, -ENC_RANGE, ENC_RANGE, "pulses", "left encoder pulses per scan"),
    InputSpec("ENC_R", 0, -ENC_RANGE, ENC_RANGE, "pulses", "right encoder pulses per scan"),
    InputSpec("REF_X", POS_Q, -POS_RANGE, POS_RANGE, "m", "reference point X"),
    InputSpec("REF_Y", POS_Q, -POS_RANGE, POS_RANGE, "m", "reference point Y"),
)
VALID = ("VALID_X", "VALID_Y", "VALID_THETA", "VALID_L", "VALID_R")


@dataclass
class ProcessInputs:
    """The program's view of the inputs: pose, pulses, reference, validity flags."""

    x: Sig
    y: Sig
    theta: Sig
    enc_l: Sig
    enc_r: Sig
    ref_x: Sig
    ref_y: Sig
    valid: tuple[Sig, Sig, Sig, Sig, Sig]


def declare_inputs(p: ProgramBuilder) -> ProcessInputs:
    """The process-image inputs (sensors, reference, validity flags) of every controller.

    Equations: MODEL.md §2 (sensors), docs/ftc.md §1.
    """
    sigs = [p.input(s.name, s.lo, s.hi, frac=s.q, unit=s.unit, doc=s.doc) for s in INPUTS]
    valid = tuple(p.bool_input(n, doc=f"new valid sample of channel {n[6:]}") for n in VALID)
    p.prog.scaling.update({s.name: f"{s.unit} * 2**{s.q}" for s in INPUTS})
    return ProcessInputs(*sigs, valid=valid)


def latch(p: ProgramBuilder, name: str, value: Sig, valid: Sig, lo: float, hi: float) -> Sig:
    """The last valid value of a channel (``interface.InputLatch``): a state updated only
    when the channel's sample is new. Returns the latched value for this scan."""
    st = p.state(name, lo, hi, frac=value.frac, doc=f"last valid {name}")
    cur = select(valid, value, st)
    st.next(cur)
    return cur


class InputStage:
    """Float measurements to the raw process image (see the module docstring)."""

    def __init__(self, speed_per_count: float):
        self.k = speed_per_count
        self.reset()

    def reset(self) -> None:
        self.rejected = 0
        self.clamped = 0
        self._buf = [0] * (len(INPUTS) + len(VALID))

    def _raw(self, value: float, spec: InputSpec) -> int | None:
        if not math.isfinite(value):
            self.rejected += 1
            return None
        if value < spec.lo or value > spec.hi:
            self.clamped += 1
            value = min(spec.hi, max(spec.lo, value))
        return int(round(value * 2.0**spec.q))

    def image(self, meas, ref) -> list[int]:
        """The process image for one scan (a list the next call overwrites)."""
        buf = self._buf
        vals = (meas.x, meas.y, meas.theta, meas.count_l, meas.count_r, ref.x, ref.y)
        valid = list(meas.valid)
        for k, (v, spec) in enumerate(zip(vals, INPUTS)):
            raw = self._raw(float(v), spec)
            if raw is not None:
                buf[k] = raw
            elif k < 5:
                valid[k] = False   # the program holds its last valid sample
            # a bad reference point: buf keeps the last good one
        n = len(INPUTS)
        for k in range(5):
            buf[n + k] = 1 if valid[k] else 0
        return buf


class BatchedInputStage:
    """``InputStage`` for ``size`` instances: ``image(values, valid, ref_x, ref_y)`` -> int64
    (12, size) in ``prog.inputs`` order (GNSS_X, GNSS_Y, GNSS_THETA, ENC_L, ENC_R, REF_X,
    REF_Y, VALID_X ... VALID_R), the stacked lists of ``InputStage.image(meas, ref)``: the
    same rejection (NaN/inf: counted in ``rejected``, the raw value holds its last good one,
    channels k < 5 reported not valid), clamping (counted in ``clamped``) and
    raw = round(value * 2**q), from the same ``INPUTS`` table.
    """

    def __init__(self, speed_per_count: float, size: int):
        self.k = speed_per_count
        self.size = int(size)
        n = len(INPUTS)
        self._lo = np.array([float(s.lo) for s in INPUTS])[:, None]
        self._hi = np.array([float(s.hi) for s in INPUTS])[:, None]
        self._scale = np.array([2.0**s.q for s in INPUTS])[:, None]
        self._n = n
        self._nv = len(VALID)
        self.reset()

    def reset(self) -> None:
        self.rejected = np.zeros(self.size, dtype=np.int64)
        self.clamped = np.zeros(self.size, dtype=np.int64)
        self._buf = np.zeros((self._n + self._nv, self.size), dtype=np.int64)

    def image(self, values, valid, ref_x, ref_y) -> np.ndarray:
        """The process images of one scan (a new array)."""
        n = self._n
        vals = np.empty((n, self.size))
        vals[0:5] = values
        vals[5] = ref_x
        vals[6] = ref_y
        fin = np.isfinite(vals)
        self.rejected += n - fin.sum(axis=0)
        v = np.where(fin, vals, 0.0)
        out = (v < self._lo) | (v > self._hi)
        self.clamped += out.sum(axis=0)
        v = np.minimum(self._hi, np.maximum(self._lo, v))
        raw = np.rint(v * self._scale).astype(np.int64)
        buf = self._buf
        np.copyto(buf[:n], raw, where=fin)
        buf[n:] = np.logical_and(valid, fin[:5])
        return buf.copy()
