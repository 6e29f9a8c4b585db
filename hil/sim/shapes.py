"""One simulation, two shapes: the arithmetic namespaces that let one function run on floats
(one scenario, ``SCALAR``) and on numpy arrays with a batch dimension (``ARRAY``), giving the
same bits (docs/architecture.md, "One simulation, two shapes").

A model function is written once against an ``ops`` namespace: ``ops.where(c, a, b)`` instead
of ``if``, ``ops.clip(x, lo, hi)``, ``ops.abs``, ``ops.sqrt``, ``ops.cos``, ``ops.sin``. The
scalar namespace is Python's own (``a if c else b``, ``math``), so a closed loop of one scenario
stays fast; the array namespace is numpy's. ``+ - * /`` are IEEE-754 double operations in both,
``sqrt`` is correctly rounded in both, and ``cos``/``sin`` are numpy's only where numpy gives the
bits of ``math`` on this machine (probed once, :func:`numpy_matches_math`); elsewhere the array
shape maps ``math`` over the batch. Both arms of an ``ops.where`` are evaluated in the array
shape, so a model guards its divisions (``where(big, x, 1.0)`` as the divisor) rather than
relying on the branch not being taken.

:func:`rk4` is the classical Runge–Kutta step loop over a state tuple, written once for both
shapes (MODEL.md §2: the plant integrates with RK4 at a fixed step while the torque is held).
"""

from __future__ import annotations

import ast
import functools
import inspect
import math
import textwrap
from collections.abc import Callable

import numpy as np

__all__ = ["SCALAR", "ARRAY", "numpy_matches_math", "rk4"]

_MATH = {"cos": math.cos, "sin": math.sin, "arctan2": math.atan2}


@functools.cache
def numpy_matches_math(name: str) -> bool:
    """Does ``np.<name>`` give the bits of ``math.<name>`` here? (probe on 8192 arguments)"""
    rng = np.random.default_rng(20240607)
    a = np.concatenate([rng.uniform(-8.0, 8.0, 4096), rng.uniform(-3000.0, 3000.0, 4096)])
    if name == "arctan2":
        b = rng.permutation(a)
        got = np.arctan2(a, b)
        want = np.array(list(map(math.atan2, a.tolist(), b.tolist())))
    else:
        got = getattr(np, name)(a)
        want = np.array(list(map(_MATH[name], a.tolist())))
    return bool(np.array_equal(got.view(np.int64), want.view(np.int64)))


def _scalar_where(c, a, b):
    return a if c else b


def _scalar_clip(x, lo, hi):
    # NaN passes through (both comparisons are false), as np.minimum(np.maximum(.)) does
    return lo if x < lo else (hi if x > hi else x)


def _array_clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


def _array_math(name: str):
    fn = getattr(np, name)
    ref = _MATH[name]

    def apply(a):
        if numpy_matches_math(name):
            return fn(a)
        return np.array(list(map(ref, np.asarray(a, dtype=float).ravel().tolist()))).reshape(
            np.shape(a))
    return apply


class _Ops:
    """An arithmetic namespace; see the module docstring."""

    def __init__(self, name, *, where, clip, abs, sqrt, cos, sin):  # noqa: A002 - ops.abs
        self.name = name
        self.where = where
        self.clip = clip
        self.abs = abs
        self.sqrt = sqrt
        self.cos = cos
        self.sin = sin

    def __repr__(self) -> str:
        return f"<ops {self.name}>"


#: floats: one scenario
SCALAR = _Ops("scalar", where=_scalar_where, clip=_scalar_clip, abs=abs, sqrt=math.sqrt,
              cos=math.cos, sin=math.sin)
#: numpy arrays of shape (B,): B scenarios in lockstep
ARRAY = _Ops("array", where=np.where, clip=_array_clip, abs=np.abs, sqrt=np.sqrt,
             cos=_array_math("cos"), sin=_array_math("sin"))


@functools.cache
def _rk4_loop(m: int):
    """The RK4 loop unrolled over an m-state (generated once per m: a loop over list
    comprehensions costs more than the model's right-hand side in the scalar shape)."""
    xs = [f"x{i}" for i in range(m)]
    stage = lambda k, s: ", ".join(f"x{i} + {s} * {k}[{i}]" for i in range(m))  # noqa: E731
    lines = [
        "def loop(f, x, h, n, args):",
        "    h2 = 0.5 * h",
        "    h6 = h / 6.0",
        f"    {', '.join(xs)}, = x",
        "    for _ in range(n):",
        f"        a = f({', '.join(xs)}, *args)",
        f"        b = f({stage('a', 'h2')}, *args)",
        f"        c = f({stage('b', 'h2')}, *args)",
        f"        d = f({stage('c', 'h')}, *args)",
    ]
    lines += [f"        x{i} = x{i} + h6 * (a[{i}] + 2.0 * (b[{i}] + c[{i}]) + d[{i}])"
              for i in range(m)]
    lines.append(f"    return [{', '.join(xs)}]")
    scope: dict = {}
    exec(compile("\n".join(lines), f"<rk4 loop, {m} states>", "exec"), scope)  # noqa: S102
    return scope["loop"]


def rk4(f: Callable[..., tuple], x: list, h: float, n: int, args: tuple = ()) -> list:
    """``n`` classical RK4 steps of ``dx/dt = f(*x, *args)`` from the state list ``x`` (the
    inputs ``args`` held); the same operations in the same order for floats and for arrays
    (so the same bits): ``x + h/6 (a + 2 (b + c) + d)`` with the stages at ``x + h/2 a``,
    ``x + h/2 b``, ``x + h c``."""
    return _rk4_loop(len(x))(f, x, h, n, args)


# -- the scalar form of a model written over ops --------------------------------------------------
def scalar_form(factory: Callable) -> Callable:
    """The factory of a model function, rewritten for floats: each ``where(c, a, b)`` call in its
    source becomes ``(a if c else b)`` and each ``clip(x, lo, hi)`` of a name ``x`` becomes
    ``(lo if x < lo else (hi if x > hi else x))``; the same arithmetic, without a Python call per
    selection (a right-hand side of the truth plant has a dozen of them). The result is
    compiled once, in the factory's module namespace; call it with ``ops=SCALAR``."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(factory)))
    fdef = tree.body[0]
    fdef.decorator_list = []

    class _Rewrite(ast.NodeTransformer):
        def visit_Call(self, node):
            self.generic_visit(node)
            name = node.func.id if isinstance(node.func, ast.Name) else None
            if name == "where" and len(node.args) == 3 and not node.keywords:
                c, a, b = node.args
                return ast.IfExp(test=c, body=a, orelse=b)
            if (name == "clip" and len(node.args) == 3 and not node.keywords
                    and isinstance(node.args[0], ast.Name)):
                x, lo, hi = node.args
                hi_arm = ast.IfExp(test=ast.Compare(x, [ast.Gt()], [hi]), body=hi, orelse=x)
                return ast.IfExp(test=ast.Compare(x, [ast.Lt()], [lo]), body=lo, orelse=hi_arm)
            return node

    tree = ast.fix_missing_locations(_Rewrite().visit(tree))
    module = inspect.getmodule(factory)
    scope = dict(vars(module))
    exec(compile(tree, f"<scalar form of {factory.__qualname__}>", "exec"), scope)  # noqa: S102
    return scope[fdef.name]
