"""The elementary functions of ``firmware_model.fixed.mathlib`` on dense grids.

* "ideal" mode (float64, exact constants): the approximation alone, within the error the
  module states (``SIN_COS_ERROR``, ``ATAN2_ERROR``; wrap, hypot and the signed powers are
  exact up to float64 rounding);
* "fixed" mode on the S7-1200 (32-bit, no LINT): within the analysis bound ``node.err`` of
  the output node from the ideal run, and so within ``err`` + the stated approximation error
  of the exact function.

Grid points where a comparison decides differently in the two modes (an input within one
LSB of a quantised constant such as pi/2) take another branch and are left out; the tests
check that this concerns a handful of points at most.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.fixed import mathlib as ml
from firmware_model.fixed.dsl import ProgramBuilder
from firmware_model.fixed.executor import compile_program
from firmware_model.fixed.ir import Op
from firmware_model.fixed.targets import S7_1200
from firmware_model.interface import wrap_angle

SLACK = 1e-12   # float64 rounding of the ideal run and of the exact functions


def run_grid(prog, images, mode):
    """Outputs (real) and comparison decisions of ``prog`` on every image."""
    exe = compile_program(prog, mode, trace=True)
    cmps = [n.id for n in prog.nodes if n.op is Op.CMP]
    outs = np.empty((len(images), len(prog.outputs)))
    dec = np.zeros((len(images), len(cmps)), dtype=bool)
    for k, img in enumerate(images):
        exe.step(img)
        outs[k] = [exe.output_real(j) for j in range(len(prog.outputs))]
        dec[k] = [bool(exe.V[i]) for i in cmps]
    return outs, dec


def real_inputs(prog, images):
    """The real values the raw images stand for, per input."""
    return [np.array([img[k] for img in images], dtype=float) * 2.0**-n.type.frac
            for k, n in enumerate(prog.inputs)]


class Case:
    """One function in one input format, run on its grid in both modes (cached)."""

    _cache: dict = {}

    def __init__(self, name, build, grid):
        self.name = name
        self.prog = build()
        self.images = grid(self.prog)
        self.ideal, dec_i = run_grid(self.prog, self.images, "ideal")
        self.fixed, dec_f = run_grid(self.prog, self.images, "fixed")
        self.same = (dec_i == dec_f).all(axis=1)
        self.x = real_inputs(self.prog, self.images)

    @classmethod
    def get(cls, name):
        if name not in cls._cache:
            cls._cache[name] = cls(name, *CASES[name])
        return cls._cache[name]

    def err(self, k):
        return self.prog.outputs[k][1].err


def _raw(x, q):
    return int(round(x * 2.0**q))


# -- programs and grids ---------------------------------------------------------------------
def build_sin_cos():
    p = ProgramBuilder("sin_cos", target=S7_1200)
    th = p.input("TH", -math.pi, math.pi, frac=28)
    with p.block("B"):
        s, c = ml.sin_cos(th)
        p.output("S", s)
        p.output("C", c)
    return p.finish()


def grid_sin_cos(prog):
    th = np.linspace(-math.pi, math.pi, 20001)
    special = [0.0, math.pi / 2, -math.pi / 2, math.pi / 4, 3.0, -3.0]
    lo, hi = prog.inputs[0].type.lo, prog.inputs[0].type.hi
    return [[min(hi, max(lo, _raw(t, 28)))] for t in [*th, *special]] + [[lo], [hi]]


def build_atan2(R, q, tiny):
    def build():
        p = ProgramBuilder("atan2", target=S7_1200)
        x = p.input("X", -R, R, frac=q)
        y = p.input("Y", -R, R, frac=q)
        with p.block("B"):
            p.output("A", ml.atan2(y, x, tiny=tiny))
        return p.finish()
    return build


def grid_atan2(R, q, tiny):
    def grid(prog):
        images = []
        for r in np.geomspace(tiny * 1.5, R * 0.999, 9):
            for a in np.linspace(-math.pi, math.pi, 721):
                images.append([_raw(r * math.cos(a), q), _raw(r * math.sin(a), q)])
        # the axes and the diagonals exactly
        for v in (tiny * 2, R / 2):
            for x, y in ((v, 0), (-v, 0), (0, v), (0, -v), (v, v), (-v, v), (v, -v), (-v, -v)):
                images.append([_raw(x, q), _raw(y, q)])
        return images
    return grid


def build_wrap():
    p = ProgramBuilder("wrap", target=S7_1200)
    a = p.input("A", -9.4, 9.4, frac=26)
    with p.block("B"):
        p.output("W", ml.wrap(a))
    return p.finish()


def grid_wrap(prog):
    pts = list(np.linspace(-9.4, 9.4, 20001))
    pts += [k * math.pi + d for k in (-2, -1, 1, 2) for d in (-1e-6, 1e-6)]
    return [[_raw(a, 26)] for a in pts]


def build_powers(R, q):
    def build():
        p = ProgramBuilder("powers", target=S7_1200)
        z = p.input("Z", -R, R, frac=q)
        w = p.input("W", -R, R, frac=q)
        with p.block("B"):
            p.output("P1", ml.signed_power_half(z))
            p.output("P3", ml.signed_power_three_halves(z))
            p.output("H", ml.hypot(z, w))
        return p.finish()
    return build


def grid_powers(R, q):
    def grid(prog):
        zs = np.concatenate([np.linspace(-R, R, 2001), R * np.geomspace(1e-7, 1.0, 500),
                             -R * np.geomspace(1e-7, 1.0, 500), [0.0]])
        ws = np.linspace(-R, R, len(zs))[::-1]
        lo, hi = prog.inputs[0].type.lo, prog.inputs[0].type.hi
        return [[min(hi, max(lo, _raw(z, q))), min(hi, max(lo, _raw(w, q)))]
                for z, w in zip(zs, ws)]
    return grid


ATAN2_FORMATS = {"atan2_unit": (1.0, 28, 0.1), "atan2_2": (2.0, 28, 0.25),
                 "atan2_10": (10.0, 26, 0.5), "atan2_100": (100.0, 20, 1.0)}
CASES = {"sin_cos": (build_sin_cos, grid_sin_cos), "wrap": (build_wrap, grid_wrap),
         "powers_unit": (build_powers(1.0, 28), grid_powers(1.0, 28)),
         "powers_50": (build_powers(50.0, 20), grid_powers(50.0, 20))}
CASES.update({k: (build_atan2(*v), grid_atan2(*v)) for k, v in ATAN2_FORMATS.items()})


# -- ideal mode: the approximations themselves ----------------------------------------------
def test_sin_cos_ideal_within_stated_error():
    c = Case.get("sin_cos")
    th = c.x[0]
    assert np.abs(c.ideal[:, 0] - np.sin(th)).max() <= ml.SIN_COS_ERROR
    assert np.abs(c.ideal[:, 1] - np.cos(th)).max() <= ml.SIN_COS_ERROR


@pytest.mark.parametrize("name", list(ATAN2_FORMATS))
def test_atan2_ideal_within_stated_error(name):
    c = Case.get(name)
    x, y = c.x
    exact = np.arctan2(y, x)
    assert np.abs(c.ideal[:, 0] - exact).max() <= ml.ATAN2_ERROR


def test_atan2_ideal_dense_ratio_grid():
    """Every ratio in [0, 1] on a fine grid, in all eight octants."""
    prog = build_atan2(1.0, 28, 1e-3)()
    exe = compile_program(prog, "ideal")
    worst = 0.0
    for r in np.linspace(0.0, 1.0, 4001):
        for sx, sy, swap in ((1, 1, False), (-1, 1, True), (-1, -1, False), (1, -1, True)):
            x, y = 0.75 * sx, 0.75 * r * sy
            if swap:
                x, y = y, x
            xi, yi = _raw(x, 28), _raw(y, 28)
            exe.step([xi, yi])
            worst = max(worst, abs(exe.output_real(0) - math.atan2(yi, xi)))
    assert worst <= ml.ATAN2_ERROR


def test_wrap_ideal_is_exact():
    c = Case.get("wrap")
    a = c.x[0]
    want = np.array([wrap_angle(v) for v in a])
    got = c.ideal[:, 0]
    assert np.all((got >= -math.pi) & (got < math.pi + 1e-15))
    assert np.abs(got - want).max() <= 1e-12


@pytest.mark.parametrize("name", ["powers_unit", "powers_50"])
def test_signed_powers_and_hypot_ideal_are_exact(name):
    c = Case.get(name)
    z, w = c.x
    scale = max(1.0, np.abs(z).max())
    assert np.abs(c.ideal[:, 0] - np.sign(z) * np.sqrt(np.abs(z))).max() <= 1e-12 * scale
    assert np.abs(c.ideal[:, 1] - z * np.sqrt(np.abs(z))).max() <= 1e-12 * scale**1.5
    assert np.abs(c.ideal[:, 2] - np.hypot(z, w)).max() <= 1e-12 * scale


# -- fixed mode on the S7-1200: within the analysis bound -----------------------------------
@pytest.mark.parametrize("name", list(CASES))
def test_fixed_within_the_analysis_bound(name):
    c = Case.get(name)
    assert c.same.mean() > 0.999, f"{(~c.same).sum()} points decide differently"
    for k in range(len(c.prog.outputs)):
        err = c.err(k)
        assert math.isfinite(err)
        diff = np.abs(c.fixed[c.same, k] - c.ideal[c.same, k])
        assert diff.max() <= err + SLACK, (name, c.prog.outputs[k][0], diff.max(), err)


def _exact(name, c):
    if name == "sin_cos":
        return [(np.sin(c.x[0]), ml.SIN_COS_ERROR), (np.cos(c.x[0]), ml.SIN_COS_ERROR)]
    if name.startswith("atan2"):
        return [(np.arctan2(c.x[1], c.x[0]), ml.ATAN2_ERROR)]
    if name == "wrap":
        return [(np.array([wrap_angle(v) for v in c.x[0]]), 0.0)]
    z, w = c.x
    return [(np.sign(z) * np.sqrt(np.abs(z)), 0.0), (z * np.sqrt(np.abs(z)), 0.0),
            (np.hypot(z, w), 0.0)]


@pytest.mark.parametrize("name", list(CASES))
def test_fixed_against_the_exact_function(name):
    c = Case.get(name)
    for k, (want, approx) in enumerate(_exact(name, c)):
        diff = np.abs(c.fixed[c.same, k] - want[c.same])
        assert diff.max() <= c.err(k) + approx + SLACK * max(1.0, np.abs(want).max())


# the bounds themselves: what the analysis promises for these formats (regression guard)
BOUNDS = {"sin_cos": (2e-4, 2e-4), "wrap": (1e-8,), "atan2_unit": (2e-3,), "atan2_2": (2e-3,),
          "atan2_10": (3e-3,), "atan2_100": (1e-2,), "powers_unit": (1e-4, 1e-4, 2e-2),
          "powers_50": (1e-3, 5e-2, 2.0)}


@pytest.mark.parametrize("name", list(CASES))
def test_analysis_bounds_are_useful(name):
    c = Case.get(name)
    for k, b in enumerate(BOUNDS[name]):
        assert c.err(k) <= b, (name, c.prog.outputs[k][0], c.err(k))


def test_fixed_sin_cos_measured_error():
    """The bound is a worst case; measured on the grid the fixed sine and cosine are within
    1e-4 of the exact functions (4.4e-5 and 8.9e-5 when written; bounds 1.6e-4, 1.7e-4).
    That is far above the polynomials' 2e-7: on the S7-1200 a product of two Q30 values is
    formed from operands pre-scaled to about 16 bits each (no 64-bit products)."""
    c = Case.get("sin_cos")
    th = c.x[0][c.same]
    assert np.abs(c.fixed[c.same, 0] - np.sin(th)).max() < 1e-4
    assert np.abs(c.fixed[c.same, 1] - np.cos(th)).max() < 1e-4


def test_range_checks():
    p = ProgramBuilder("bad", target=S7_1200)
    a = p.input("A", -4.0, 4.0, frac=26)
    b = p.input("B", -10.0, 10.0, frac=26)
    with p.block("B"):
        with pytest.raises(ValueError, match=r"^sin_cos: theta range .* exceeds \[-pi, pi\]"):
            ml.sin_cos(a)
        with pytest.raises(ValueError, match=r"^wrap: range .* exceeds \[-3 pi, 3 pi\]$"):
            ml.wrap(b)
