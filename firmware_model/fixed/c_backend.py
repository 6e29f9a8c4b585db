"""A second back end of the executor: the IR program compiled to C by the system C compiler.

``compile_c(prog)`` writes one C function ``step(I, S, F, O)`` whose body is the program's
schedule node by node, exactly as ``executor.python_source`` writes it in Python, compiles it
once with ``cc -O1 -shared`` into a cache directory (``$TMV_FTC_CACHE`` or
``~/.cache/tmv-ftc/c``, keyed by the hash of the source) and loads it with ``ctypes``. The
object it returns, :class:`CProgram`, has the interface of ``executor.CompiledProgram``
(``step``, ``reset``, ``S``, ``F``, ``O``, ``flagged_sites``, ``output_real``, ...), so
``FixedPointController(backend="c")`` runs on it unchanged.

Semantics (``ir``'s, defined there once): every value is held in ``int64_t``, which is exact
because the range analysis proves every value and every intermediate (the sum before the
limit, the product before its rescale) inside the DINT range; so no C operation can overflow
and none has undefined behaviour. C99's ``/`` truncates toward zero, which *is* ``ir``'s
division and ``scale(x, -k)`` (written ``x / 2**k``, the literal a power of two, as in the
strict-IEC ST); SQRT is the exact integer square root (``floor(sqrt(double))`` with a +-1
correction, exact for operands below 2**52); saturation sites clamp and latch ``F[site]``.
BOOLs are 0/1. Only the fixed mode exists here (the float modes stay in Python).

Bit-identical to the Python executor: ``tests/test_c_backend.py`` (every op on random rows,
the three controllers on recorded E3 inputs and on hypothesis rows, the closed loop).
Without a C compiler ``compile_c`` raises ``CBackendUnavailable`` with the reason; nothing else
depends on it.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from firmware_model.fixed.executor import ProgramInspection
from firmware_model.fixed.ir import Node, Op, Program, scale

__all__ = ["c_source", "compile_c", "CProgram", "CBackendUnavailable", "c_compiler"]

_CREL = {"lt": "<", "le": "<=", "gt": ">", "ge": ">=", "eq": "==", "ne": "!="}


class CBackendUnavailable(RuntimeError):
    """No working C compiler (or the compile failed): the message says which."""


def _v(n: Node) -> str:
    return f"v{n.id}"


def _lit(v: int) -> str:
    return f"INT64_C({v})" if v >= 0 else f"(-INT64_C({-v}))"


class _CEmitter:
    def __init__(self, prog: Program):
        self.p = prog
        self.lines: list[str] = []

    def emit(self, s: str) -> None:
        self.lines.append("    " + s)

    def ref(self, n: Node) -> str:
        if n.op is Op.CONST:
            return _lit(int(n.attrs["value"]))
        return _v(n)

    def scaled(self, n: Node, q: int) -> str:
        if n.op is Op.CONST and not n.is_bool:
            return _lit(scale(n.attrs["value"], q - n.type.frac))
        name = self.ref(n)
        if n.is_bool:
            return name
        d = q - n.type.frac
        if d == 0:
            return name
        if d > 0:
            return f"({name} * {_lit(1 << d)})"
        return f"({name} / {_lit(1 << -d)})"

    def site(self, n: Node, v: str, lo: int, hi: int) -> None:
        self.emit(f"if ({v} > {_lit(hi)}) {{ {v} = {_lit(hi)}; F[{n.site}] = 1; }}")
        self.emit(f"else if ({v} < {_lit(lo)}) {{ {v} = {_lit(lo)}; F[{n.site}] = 1; }}")

    def node(self, n: Node) -> None:  # noqa: C901 - one branch per op, as in the executor
        op = n.op
        v = _v(n)
        q = 0 if n.is_bool else n.type.frac
        a = n.args
        decl = f"int64_t {v} ="
        if op is Op.CONST:
            return  # literals where used
        if op is Op.INPUT:
            k = self.p.inputs.index(n)
            self.emit(f"{decl} (I[{k}] != 0);" if n.is_bool else f"int64_t {v} = I[{k}];")
        elif op is Op.STATE:
            self.emit(f"{decl} S[{n.attrs['state'].index}];")
        elif op in (Op.ADD, Op.SUB):
            sym = "+" if op is Op.ADD else "-"
            self.emit(f"int64_t {v} = {self.scaled(a[0], q)} {sym} {self.scaled(a[1], q)};")
        elif op is Op.NEG:
            self.emit(f"int64_t {v} = -{self.scaled(a[0], q)};")
        elif op is Op.ABS:
            x = self.scaled(a[0], q)
            self.emit(f"int64_t {v} = {x}; if ({v} < 0) {v} = -{v};")
        elif op is Op.MUL:
            sa, sb = n.attrs["pre"]
            x = self.scaled(a[0], a[0].type.frac - sa)
            y = self.scaled(a[1], a[1].type.frac - sb)
            post = n.attrs["post"]
            if post:
                self.emit(f"int64_t {v} = ({x} * {y}) / {_lit(1 << post)};")
            else:
                self.emit(f"int64_t {v} = {x} * {y};")
        elif op is Op.DIV:
            m, k = n.attrs["num"], n.attrs["den"]
            x = self.scaled(a[0], a[0].type.frac + m)
            y = self.scaled(a[1], a[1].type.frac - k)
            self.emit(f"int64_t {v} = {x} / {y};")
        elif op is Op.SQRT:
            x = self.scaled(a[0], a[0].type.frac + n.attrs["pre"])
            self.emit(f"int64_t {v} = isqrt64({x});")
        elif op in (Op.MIN, Op.MAX):
            x, y = self.scaled(a[0], q), self.scaled(a[1], q)
            rel = "<" if op is Op.MIN else ">"
            self.emit(f"int64_t {v}; {{ const int64_t x_ = {x}, y_ = {y}; "
                      f"{v} = (y_ {rel} x_) ? y_ : x_; }}")
        elif op is Op.LIMIT:
            lo, hi = n.attrs["bounds"]
            self.emit(f"int64_t {v} = {self.scaled(a[0], q)};")
            self.emit(f"if ({v} > {_lit(hi)}) {v} = {_lit(hi)}; "
                      f"else if ({v} < {_lit(lo)}) {v} = {_lit(lo)};")
        elif op is Op.SEL:
            self.emit(f"int64_t {v} = {self.ref(a[0])} ? {self.scaled(a[2], q)} : "
                      f"{self.scaled(a[1], q)};")
        elif op is Op.CMP:
            cq = n.attrs["q"]
            self.emit(f"{decl} ({self.scaled(a[0], cq)} {_CREL[n.attrs['rel']]} "
                      f"{self.scaled(a[1], cq)});")
        elif op is Op.AND:
            self.emit(f"{decl} ({self.ref(a[0])} && {self.ref(a[1])});")
        elif op is Op.OR:
            self.emit(f"{decl} ({self.ref(a[0])} || {self.ref(a[1])});")
        elif op is Op.NOT:
            self.emit(f"{decl} !{self.ref(a[0])};")
        elif op is Op.CAST:
            if "pre_limit" in n.attrs:
                lo, hi = n.attrs["pre_limit"]
                t = f"t{n.id}"
                self.emit(f"int64_t {t} = {self.ref(a[0])};")
                self.site(n, t, lo, hi)
                self.emit(f"int64_t {v} = {t} * {_lit(1 << (q - a[0].type.frac))};")
                return
            self.emit(f"int64_t {v} = {self.scaled(a[0], q)};")
        elif op is Op.LOOKUP:
            self.emit(f"{decl} TAB_{n.attrs['table'].name}[{self.ref(a[0])}];")
        elif op is Op.B2I:
            self.emit(f"{decl} {self.ref(a[0])} ? 1 : 0;")
        else:  # pragma: no cover - every op is handled above
            raise NotImplementedError(op)
        if n.site is not None:
            self.site(n, v, n.type.lo, n.type.hi)

    def source(self) -> str:
        p = self.p
        head = [f"/* generated by firmware_model.fixed.c_backend: program {p.name!r} */",
                "#include <stdint.h>", "#include <math.h>", "",
                "static int64_t isqrt64(int64_t x) {",
                "    int64_t y = (int64_t)sqrt((double)x);",
                "    while (y * y > x) y--;",
                "    while ((y + 1) * (y + 1) <= x) y++;",
                "    return y;",
                "}", ""]
        for tab in p.tables:
            vals = ", ".join(_lit(int(x)) for x in tab.values)
            head.append(f"static const int64_t TAB_{tab.name}[{len(tab.values)}] = {{{vals}}};")
        head += ["", "void step(const int64_t *I, int64_t *S, int64_t *F, int64_t *O) {"]
        for n in p.nodes:
            self.node(n)
        for st in p.states:
            self.emit(f"S[{st.index}] = {self.ref(st.next)};")
        for k, (_, n, _) in enumerate(p.outputs):
            self.emit(f"O[{k}] = {self.ref(n)};")
        return "\n".join(head + self.lines + ["}", ""])


def c_source(prog: Program) -> str:
    """The C source of the program's step function (what ``compile_c`` compiles)."""
    return _CEmitter(prog).source()


def c_compiler() -> str | None:
    """The C compiler ``compile_c`` uses: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on PATH."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _cache_dir() -> Path:
    root = os.environ.get("TMV_FTC_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "tmv-ftc" / "c"


def _build(src: str) -> Path:
    cc = c_compiler()
    if cc is None:
        raise CBackendUnavailable("no C compiler found (set CC, or install cc/gcc/clang); "
                                  "the Python executor needs none")
    key = hashlib.sha256((cc + "\n-O1\n" + src).encode()).hexdigest()[:24]
    out = _cache_dir() / f"step_{key}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        c_file = Path(tmp) / "step.c"
        c_file.write_text(src)
        so = Path(tmp) / "step.so"
        r = subprocess.run([cc, "-O1", "-shared", "-fPIC", "-o", str(so), str(c_file), "-lm"],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise CBackendUnavailable(f"{cc} failed on the generated C:\n{r.stderr[-2000:]}")
        os.replace(so, out)   # atomic: concurrent builders leave one good file
    return out


class CProgram(ProgramInspection):
    """``executor.CompiledProgram``'s interface over the compiled C step (fixed mode only; the
    inspection methods are ``executor.ProgramInspection``'s).

    ``S``, ``F`` and ``O`` are ``ctypes`` arrays of ``int64`` (indexing gives ints, as the
    executor's lists do); ``step(inputs)`` copies the inputs into a preallocated array, calls
    the C function and returns ``O``.
    """

    def __init__(self, prog: Program):
        self.prog = prog
        self.mode = "fixed"
        self.source = c_source(prog)
        self.library = _build(self.source)
        lib = ctypes.CDLL(str(self.library))
        arr = ctypes.c_int64
        self.I = (arr * max(1, len(prog.inputs)))()
        self.S = (arr * max(1, len(prog.states)))()
        self.F = (arr * max(1, len(prog.sites)))()
        self.O = (arr * max(1, len(prog.outputs)))()
        self._n_in = len(prog.inputs)
        fn = lib.step
        fn.restype = None
        fn.argtypes = [ctypes.POINTER(arr)] * 4
        self._lib = lib
        self._fn = fn
        self._args = (self.I, self.S, self.F, self.O)
        self.reset()

    def reset(self) -> None:
        for st in self.prog.states:
            self.S[st.index] = int(st.init)
        for k in range(len(self.F)):
            self.F[k] = 0

    def step(self, inputs):
        self.I[:self._n_in] = inputs
        self._fn(*self._args)
        return self.O


def compile_c(prog: Program) -> CProgram:
    """The program compiled to C (fixed mode); ``CBackendUnavailable`` without a compiler."""
    return CProgram(prog)
