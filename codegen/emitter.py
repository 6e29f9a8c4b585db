"""The emitter core: one visitor over the IR that builds the POUs of the generated code.

It walks a :class:`firmware_model.fixed.ir.Program` and returns a list of :class:`Pou`
objects (declarations + statement lines) that the dialects (``codegen.dialects``) render as
strict IEC 61131-3, Siemens SCL or PLCopen XML. The statements follow the integer semantics
of ``firmware_model.fixed.ir`` exactly, the way the Python executor
(``firmware_model.fixed.executor``) emits them, one statement per IR node:

* scalings are multiplications or divisions by power-of-two literals (``x * 1024``,
  ``x / 1024``), never SHL/SHR; DINT division truncates toward zero in every dialect;
* saturation sites are an ``IF .. ELSIF .. END_IF`` that limits the value to its declared
  range and latches ``SatFlags[site]``; a CAST site that scales up limits *before* the
  scaling, at ``attrs['pre_limit']``;
* MUL pre-scales its operands (``pre``) and, on a LINT target, forms the product in LINT
  (``DINT_TO_LINT``) before the post-scaling and ``LINT_TO_DINT``; DIV scales numerator and
  divisor (``num``, ``den``); SQRT pre-scales and calls the ``TmvFtc_ISqrt`` function
  (``ir.isqrt_plc``: a compare cascade and a fixed number of Newton steps); CMP compares
  at ``attrs['q']``; SEL keeps the IEC argument order ``SEL(g, in0, in1)``;
* the REAL profile (executor mode ``"real32"``): REAL variables and literals, no scalings,
  saturation to the declared real range.

Structure: one FUNCTION_BLOCK per ``ir.Block`` (values crossing blocks are its VAR_INPUT /
VAR_OUTPUT, block-level states its VARs with their initial values), a top-level
FUNCTION_BLOCK whose interface is the process image (plus ``SatFlags`` and ``OVERFLOW``) and
which owns the program-level states, constant tables as arrays.
"""

from __future__ import annotations

import re

from codegen.errors import CodegenError
from codegen.names import UniqueNames, pou_names, sanitize
from codegen.pou import (
    ArrayType,
    FbType,
    NamedType,
    Pou,
    Section,
    Syntax,
    Var,
    comment_real,
    int_literal,
    r32,
    real_literal,
)
from codegen.text import ascii_text
from firmware_model.fixed.backends.base import OpVisitor
from firmware_model.fixed.ir import (
    DINT_MAX,
    ISQRT_LEAVES,
    ISQRT_NEWTON_STEPS,
    Node,
    Op,
    Program,
    Table,
    scale,
)
from firmware_model.fixed.lowering import aliases, shared_scalings, state_reads_in_place
from firmware_model.fixed.naming import statement_of, value_names
from firmware_model.version import version

__all__ = ["ArrayType", "FbType", "NamedType", "Var", "Section", "Pou", "Syntax", "IrEmitter",
           "CodegenError", "generator_version", "real_literal", "int_literal", "r32",
           "pou_names", "MODES"]

MODES = ("fixed", "real32")
#: The global data block that holds the constant tables (SCL; IEC keeps them as VAR CONSTANT)
GAINS_DB = "TmvFtc_Gains"
MAX_LITERAL_SHIFT = 30


def generator_version() -> str:
    """The version written into every generated header (``firmware_model.version``)."""
    return version()


# -- the IR walker -------------------------------------------------------------------------
class _Ctx:
    """One POU being emitted: the expression of every node visible in it."""

    def __init__(self, block):
        self.block = block
        self.expr: dict[int, str] = {}
        self.lines: list[str] = []
        self.level = 0
        self.temps: list[Var] = []
        self.scaled: dict[tuple, str] = {}  # shared scalings already computed in this POU
        self.group: tuple | None = None  # the DSL statement of the last comment


class IrEmitter(OpVisitor):
    """Builds the POUs of ``prog`` for one syntax; ``on_<op>`` methods emit each IR op (one
    per ``ir.Op``, dispatched by ``backends.base.OpVisitor.visit``, which refuses a visitor
    that lacks one)."""

    def __init__(self, prog: Program, syntax: Syntax | None = None, mode: str = "fixed",
                 version: str | None = None):
        if mode not in MODES:
            raise CodegenError(f"unknown codegen mode {mode!r}; expected one of {MODES!r}")
        self.p = prog
        self.sx = syntax or Syntax()
        self.mode = mode
        self.real = mode == "real32"
        self.lint = bool(getattr(prog.target, "allow_lint", False)) and not self.real
        self.version = generator_version() if version is None else version
        self.pnames = pou_names(prog)
        self.shared = set() if self.real else shared_scalings(prog, self.lint)
        self.in_place = state_reads_in_place(prog)
        self.aliases = {} if self.real else aliases(prog)  # REAL: the constant is a factor
        #: nodes the ST writes no statement for (their expression is another variable)
        self.no_var = self.in_place | set(self.aliases)
        self._assign_names()
        self._interfaces()

    # -- types and literals ------------------------------------------------------------------
    @property
    def num(self) -> str:
        return "REAL" if self.real else "DINT"

    def vtype(self, n_or_type) -> str:
        t = n_or_type.type if isinstance(n_or_type, Node) else n_or_type
        return "BOOL" if t.is_bool else self.num

    def lit(self, v: int) -> str:
        """An integer literal inside an expression (negative ones parenthesised)."""
        return str(v) if v >= 0 else f"({v})"

    def rlit(self, x: float) -> str:
        s = real_literal(x)
        return f"({s})" if s.startswith("-") else s

    def bool_lit(self, b) -> str:
        return "TRUE" if b else "FALSE"

    def init_value(self, t, raw: int) -> str:
        if t.is_bool:
            return self.bool_lit(raw)
        if self.real:
            return real_literal(raw * 2.0**-t.frac)
        return int_literal(raw)

    def qcomment(self, n_or_type) -> str:
        t = n_or_type.type if isinstance(n_or_type, Node) else n_or_type
        if t.is_bool:
            return ""
        lo, hi = t.lo * 2.0**-t.frac, t.hi * 2.0**-t.frac
        if self.real:
            return f"[{comment_real(lo)}, {comment_real(hi)}]"
        return f"Q{t.frac}, [{comment_real(lo)}, {comment_real(hi)}]"

    # -- names -------------------------------------------------------------------------------
    def _assign_names(self) -> None:
        p = self.p
        nm = UniqueNames()
        self.namer = nm
        for v in self.pnames.values():
            nm.reserve(v)
        self.inst = {}
        for b in p.blocks:
            self.inst[b.name] = nm.fresh("fb" + sanitize(b.name), "inst")
        for fixed in ("SatFlags", "OVERFLOW", "SiteIndex"):
            nm.reserve(fixed)
        self.in_names = {}
        for n in p.inputs:
            self.in_names[n.id] = nm.fresh(n.attrs["name"], "in")
        self.out_names = [nm.fresh(name, "out") for name, _, _ in p.outputs]
        self.state_names = {}
        for st in p.states:
            self.state_names[id(st)] = nm.fresh(st.name, "state")
        self.table_names = {}
        for t in p.tables:
            self.table_names[t.name] = nm.fresh(t.name, "tab")
        self.names: dict[int, str] = {}
        readable = value_names(p)
        for n in p.nodes:
            if n.op is Op.CONST:
                continue
            if n.op is Op.INPUT:
                if n.is_bool:
                    self.names[n.id] = self.in_names[n.id]
                else:
                    self.names[n.id] = nm.fresh(self.in_names[n.id] + "_sat", str(n.id))
            elif n.op is Op.STATE:
                st = n.attrs["state"]
                self.names[n.id] = nm.fresh(self.state_names[id(st)] + "_prev", str(n.id))
            elif n.id in readable:  # the DSL program's name (firmware_model/fixed/naming.py)
                self.names[n.id] = nm.fresh(readable[n.id])
            else:
                self.names[n.id] = nm.fresh(f"t{n.id}", str(n.id))

    def _interfaces(self) -> None:
        """Per block: the values it receives (VAR_INPUT) and the ones it passes on."""
        p = self.p
        self.ins: dict[str, dict[int, Node]] = {b.name: {} for b in p.blocks}
        self.outs: dict[str, dict[int, Node]] = {b.name: {} for b in p.blocks}

        def use(user_block, a: Node):
            if a.op is Op.CONST:
                return
            if a.block is not None and a.block is not user_block:
                self.outs[a.block.name][a.id] = a
            if user_block is not None and a.block is not user_block:
                self.ins[user_block.name][a.id] = a

        for n in p.nodes:
            for a in n.args:
                use(n.block, a)
        for st in p.states:
            use(st.block, st.next)
        for _, n, _ in p.outputs:
            use(None, n)
        for b in p.blocks:
            self.ins[b.name] = dict(sorted(self.ins[b.name].items()))
            self.outs[b.name] = dict(sorted(self.outs[b.name].items()))
        self.uses_sqrt = any(n.op is Op.SQRT for n in p.nodes) and not self.real
        self.block_sites = {b.name: any(n.site is not None for n in b.nodes) for b in p.blocks}

    # -- statement helpers -------------------------------------------------------------------
    def emit(self, s: str) -> None:
        self.ctx.lines.append(self.sx.indent * self.ctx.level + s)

    def ref(self, n: Node) -> str:
        if n.op is Op.CONST:
            if self.real:
                return self.rlit(r32(float(n.attrs.get("real", 0.0))))
            return self.lit(n.attrs["value"])
        try:
            return self.ctx.expr[n.id]
        except KeyError:
            where = self.ctx.block.name if self.ctx.block is not None else "the top level"
            raise CodegenError(f"node {n.text()} is used in {where} before it is "
                               f"computed") from None

    def pow2(self, e: str, d: int) -> str:
        """e * 2**d as literal multiplications/divisions (chunks of at most 2**30)."""
        while d > 0:
            k = min(d, MAX_LITERAL_SHIFT)
            e = f"({e} * {1 << k})"
            d -= k
        while d < 0:
            k = min(-d, MAX_LITERAL_SHIFT)
            e = f"({e} / {1 << k})"
            d += k
        return e

    def scaled(self, n: Node, q: int) -> str:
        """n brought to frac q (``ir.scale``); a constant is scaled when it is emitted."""
        if self.real or n.is_bool:
            return self.ref(n)
        d = q - n.type.frac
        if n.op is Op.CONST:
            return self.lit(scale(n.attrs["value"], d))
        e = self.ref(n)
        if d == 0:
            return e
        ctx = self.ctx
        key = (ctx.block.name if ctx.block is not None else None, n.id, q)
        if key not in self.shared:
            return self.pow2(e, d)
        if key not in ctx.scaled:  # first use in this POU: compute it once
            name = self.namer.fresh(f"{self.names[n.id]}_q{q}" if q >= 0
                                    else f"{self.names[n.id]}_qm{-q}")
            ctx.temps.append(Var(name, "DINT", comment=f"{self.names[n.id]} in Q{q}, "
                                                         f"shared by its users here"))
            ctx.scaled[key] = self.sx.local(name)
            self.emit(f"{ctx.scaled[key]} := {self.pow2(e, d)};")
        return ctx.scaled[key]

    def local(self, n: Node) -> str:
        return self.sx.local(self.names[n.id])

    def assign(self, n: Node, expr: str) -> None:
        self.emit(f"{self.local(n)} := {expr};")

    def saturate(self, v: str, lo: str, hi: str, site: int) -> None:
        flag = f"{self.sx.sat_flag(str(site))} := TRUE;"
        self.emit(f"IF {v} > {hi} THEN")
        self.ctx.level += 1
        self.emit(f"{v} := {hi};")
        self.emit(flag)
        self.ctx.level -= 1
        self.emit(f"ELSIF {v} < {lo} THEN")
        self.ctx.level += 1
        self.emit(f"{v} := {lo};")
        self.emit(flag)
        self.ctx.level -= 1
        self.emit("END_IF;")

    def site(self, n: Node) -> None:
        t = n.type
        if self.real:
            lo, hi = self.rlit(r32(t.lo * 2.0**-t.frac)), self.rlit(r32(t.hi * 2.0**-t.frac))
        else:
            lo, hi = self.lit(t.lo), self.lit(t.hi)
        self.saturate(self.local(n), lo, hi, n.site)

    # -- the visitor -------------------------------------------------------------------------
    def node(self, n: Node) -> None:
        if n.op is Op.STATE and n.id in self.in_place:  # read the instance variable itself
            self.ctx.expr[n.id] = self.sx.local(self.state_names[id(n.attrs["state"])])
            return
        if n.id in self.aliases:  # a product by a raw 1: the operand's variable
            self.ctx.expr[n.id] = self.ref(self.aliases[n.id])
            return
        self.group_comment(n)
        self.visit(n)
        self.ctx.expr[n.id] = self.local(n)
        if n.site is not None and not (n.op is Op.CAST and "pre_limit" in n.attrs
                                       and not self.real):
            self.site(n)

    def group_comment(self, n: Node) -> None:
        """A one-line comment before the statements of each DSL statement: its Python text,
        file and line, and the MODEL.md / docs sections its function cites."""
        st = statement_of(n)
        key = (st.file, st.line) if st is not None else None
        if key is None or key == self.ctx.group:
            return
        self.ctx.group = key
        self.emit(self.sx.comment(ascii_flat(st.comment())))

    def on_const(self, n: Node) -> None:  # pragma: no cover - constants are inlined
        raise CodegenError("constants are inlined as literals")

    def on_input(self, n: Node) -> None:
        raw = self.sx.local(self.in_names[n.id])
        if self.real:
            self.assign(n, f"DINT_TO_REAL({raw}) * {self.rlit(2.0 ** -n.type.frac)}")
        else:
            self.assign(n, raw)

    def on_state(self, n: Node) -> None:
        st = n.attrs["state"]
        self.assign(n, self.sx.local(self.state_names[id(st)]))

    def on_add(self, n: Node) -> None:
        q = n.type.frac
        self.assign(n, f"{self.scaled(n.args[0], q)} + {self.scaled(n.args[1], q)}")

    def on_sub(self, n: Node) -> None:
        q = n.type.frac
        self.assign(n, f"{self.scaled(n.args[0], q)} - {self.scaled(n.args[1], q)}")

    def on_neg(self, n: Node) -> None:
        e = self.scaled(n.args[0], n.type.frac)
        self.assign(n, f"-{e}" if re.fullmatch(r"[#\w.]+", e) else f"-({e})")

    def on_abs(self, n: Node) -> None:
        self.assign(n, self.sx.call("ABS", [("IN", self.scaled(n.args[0], n.type.frac))]))

    def on_mul(self, n: Node) -> None:
        a, b = n.args
        if self.real:
            self.assign(n, f"{self.ref(a)} * {self.ref(b)}")
            return
        sa, sb = n.attrs["pre"]
        x = self.scaled(a, a.type.frac - sa)
        y = self.scaled(b, b.type.frac - sb)
        post = n.attrs["post"]
        if post:
            if not self.lint:
                raise CodegenError(f"{n.text()}: a post-scaled product needs LINT, which the "
                                   f"target {getattr(self.p.target, 'name', '?')!r} lacks")
            ly = y if b.op is Op.CONST else f"DINT_TO_LINT({y})"
            prod = f"DINT_TO_LINT({x}) * {ly}"
            self.assign(n, f"LINT_TO_DINT({self.pow2(prod, -post)})")
        else:
            self.assign(n, f"{x} * {y}")

    def on_div(self, n: Node) -> None:
        a, b = n.args
        if self.real:
            self.assign(n, f"{self.ref(a)} / {self.ref(b)}")
            return
        m, k = n.attrs["num"], n.attrs["den"]
        y = self.scaled(b, b.type.frac - k)
        if self.lint and m > 0 and a.op is not Op.CONST and (a.type.mag << m) > DINT_MAX:
            num = self.pow2(f"DINT_TO_LINT({self.ref(a)})", m)
            self.assign(n, f"LINT_TO_DINT({num} / DINT_TO_LINT({y}))")
            return
        x = self.scaled(a, a.type.frac + m)
        if self.lint and a.op is Op.CONST and abs(scale(a.attrs["value"], m)) > DINT_MAX:
            # a constant numerator beyond DINT: a typed LINT literal (an untyped one would
            # take the divisor's type, DINT, and not fit it)
            num = scale(a.attrs["value"], m)
            self.assign(n, f"LINT_TO_DINT(LINT#{num} / DINT_TO_LINT({y}))" if num >= 0 else
                        f"LINT_TO_DINT(-LINT#{-num} / DINT_TO_LINT({y}))")
            return
        self.assign(n, f"{x} / {y}")

    def on_sqrt(self, n: Node) -> None:
        a = n.args[0]
        if self.real:
            self.assign(n, self.sx.call("SQRT", [("IN", self.ref(a))]))
            return
        x = self.scaled(a, a.type.frac + n.attrs["pre"])
        self.assign(n, f"{self.sx.pou(self.pnames['(isqrt)'])}(N := {x})")

    def on_min(self, n: Node) -> None:
        q = n.type.frac
        self.assign(n, self.sx.call("MIN", [("IN1", self.scaled(n.args[0], q)),
                                            ("IN2", self.scaled(n.args[1], q))]))

    def on_max(self, n: Node) -> None:
        q = n.type.frac
        self.assign(n, self.sx.call("MAX", [("IN1", self.scaled(n.args[0], q)),
                                            ("IN2", self.scaled(n.args[1], q))]))

    def on_limit(self, n: Node) -> None:
        q = n.type.frac
        lo, hi = n.attrs["bounds"]
        if self.real:
            slo, shi = self.rlit(r32(lo * 2.0**-q)), self.rlit(r32(hi * 2.0**-q))
        else:
            slo, shi = self.lit(lo), self.lit(hi)
        self.assign(n, self.sx.call("LIMIT", [("MN", slo), ("IN", self.scaled(n.args[0], q)),
                                              ("MX", shi)]))

    def on_sel(self, n: Node) -> None:
        q = n.type.frac
        g, in0, in1 = n.args
        self.assign(n, self.sx.call("SEL", [("G", self.ref(g)), ("IN0", self.scaled(in0, q)),
                                            ("IN1", self.scaled(in1, q))]))

    _REL = {"lt": "<", "le": "<=", "gt": ">", "ge": ">=", "eq": "=", "ne": "<>"}

    def on_cmp(self, n: Node) -> None:
        q = n.attrs["q"]
        rel = self._REL[n.attrs["rel"]]
        self.assign(n, f"{self.scaled(n.args[0], q)} {rel} {self.scaled(n.args[1], q)}")

    def on_and(self, n: Node) -> None:
        self.assign(n, f"{self.ref(n.args[0])} AND {self.ref(n.args[1])}")

    def on_or(self, n: Node) -> None:
        self.assign(n, f"{self.ref(n.args[0])} OR {self.ref(n.args[1])}")

    def on_not(self, n: Node) -> None:
        self.assign(n, f"NOT {self.ref(n.args[0])}")

    def on_cast(self, n: Node) -> None:
        a = n.args[0]
        if self.real:
            if n.attrs.get("int"):
                self.assign(n, f"DINT_TO_REAL(TRUNC({self.ref(a)}))")
            else:
                self.assign(n, self.ref(a))
            return
        q = n.type.frac
        if "pre_limit" in n.attrs:
            lo, hi = n.attrs["pre_limit"]
            v = self.local(n)
            self.assign(n, self.ref(a))
            self.saturate(v, self.lit(lo), self.lit(hi), n.site)
            self.emit(f"{v} := {self.pow2(v, q - a.type.frac)};")
            return
        self.assign(n, self.scaled(a, q))

    def on_lookup(self, n: Node) -> None:
        tab: Table = n.attrs["table"]
        idx = self.ref(n.args[0])
        if self.real:
            idx = f"TRUNC({idx})"
        self.assign(n, f"{self.sx.global_var(GAINS_DB, self.table_names[tab.name])}[{idx}]")

    def on_b2i(self, n: Node) -> None:
        zero, one = ("0.0", "1.0") if self.real else self.sx.int_pair
        self.assign(n, self.sx.call("SEL", [("G", self.ref(n.args[0])), ("IN0", zero),
                                            ("IN1", one)]))

    # -- POUs --------------------------------------------------------------------------------
    def header(self, title: str, source: str = "", equations: str = "", doc: str = "",
               extra: tuple[str, ...] = ()) -> list[str]:
        tname = getattr(self.p.target, "name", str(self.p.target))
        prof = "REAL (32-bit float)" if self.real else (
            "fixed point, DINT with LINT products" if self.lint else "fixed point, DINT only")
        lines = [title]
        if doc:
            lines += [f"  {s}" for s in doc.strip().splitlines()]
        if equations:
            eq = equations if equations.lstrip().startswith("MODEL.md") else \
                f"MODEL.md {equations}"
            lines.append(f"Implements: {eq}")
        if source:
            lines.append(f"Python source: {source}")
        lines.append(f"Program: {self.p.name}, target {tname}, profile {prof}")
        lines.append(f"Generator: tmv-ftc codegen {self.version}; gain hash "
                     f"{self.p.gains_hash or '(none)'}")
        lines += list(extra)
        lines.append("Generated from the fixed-point IR; do not edit by hand, regenerate.")
        return lines

    def tables_used(self, nodes) -> list[Table]:
        seen = {}
        for n in nodes:
            if n.op is Op.LOOKUP:
                seen[n.attrs["table"].name] = n.attrs["table"]
        return [t for t in self.p.tables if t.name in seen]

    def table_var(self, t: Table) -> Var:
        if self.real:
            vals = [real_literal(r32(x)) for x in t.real]
            base = "REAL"
        else:
            vals = [int_literal(v) for v in t.values]
            base = "DINT"
        doc = ascii_flat(t.doc)
        cmt = f"{doc + '; ' if doc else ''}{self.qcomment(t.type)}"
        if t.source:
            cmt += f"; from {ascii_flat(t.source)}"
        return Var(self.table_names[t.name], ArrayType(0, len(vals) - 1, base), vals, cmt)

    def site_array(self) -> ArrayType:
        return ArrayType(0, max(len(self.p.sites), 1) - 1, "BOOL")

    @property
    def sat_type(self) -> NamedType:
        """The named type of ``SatFlags``, shared by the top FB and every block FB."""
        return NamedType(self.pnames["(satflags)"], self.site_array())

    def type_decls(self) -> list[NamedType]:
        """The derived data types the POUs use, to be declared before them."""
        return [self.sat_type]

    def block_pou(self, b) -> Pou:
        self.ctx = ctx = _Ctx(b)
        ins, outs = self.ins[b.name], self.outs[b.name]
        sec_in = Section("input")
        for nid, n in ins.items():
            name = self.names[nid]
            sec_in.vars.append(Var(name, self.vtype(n), comment=self._from(n)))
            ctx.expr[nid] = self.sx.local(name)
        sec_io = Section("in_out")
        if self.block_sites[b.name]:
            sec_io.vars.append(Var("SatFlags", self.sat_type,
                                   comment="overflow flags of the saturation sites (latched)"))
        sec_out, sec_var, sec_temp = Section("output"), Section("var"), Section("temp")
        for st in b.states:
            sec_var.vars.append(Var(self.state_names[id(st)], self.vtype(st.type),
                                    self.init_value(st.type, st.init),
                                    self._state_comment(st)))
        holds = {h.node.id: h for h in b.holds}
        for n in b.nodes:
            if n.op is Op.CONST:
                continue
            if n.id not in self.no_var:
                v = Var(self.names[n.id], self.vtype(n), comment=self._node_comment(n))
                if n.id in holds:
                    # a rated block's VAR_OUTPUT keeps its value between the scans it runs
                    # on; before the first, the hold's initial value (ir module docstring)
                    v.init = self.init_value(n.type, holds[n.id].init)
                    v.comment = (v.comment + "; " if v.comment else "") + \
                        "held between the block's slots"
                (sec_out if n.id in outs else sec_temp).vars.append(v)
            self.node(n)
        sec_temp.vars += ctx.temps
        if b.states:
            self.emit(self.sx.comment("state update (the values for the next scan)"))
        for st in b.states:
            self.emit(f"{self.sx.local(self.state_names[id(st)])} := {self.ref(st.next)};")
        tabs = self.tables_used(b.nodes)
        sec_const = Section("constant", [self.table_var(t) for t in tabs])
        hdr = self.header(f"FUNCTION_BLOCK {self.pnames[b.name]}: block {b.name}",
                          b.source, b.equations, b.doc)
        sections = [s for s in (sec_in, sec_out, sec_io, sec_var, sec_const, sec_temp)
                    if s.vars]
        uses = [self.pnames["(isqrt)"]] if (self.uses_sqrt and
                                             any(n.op is Op.SQRT for n in b.nodes)) else []
        return Pou("function_block", self.pnames[b.name], hdr, sections, ctx.lines,
                   role="block", uses=uses)

    def _from(self, n: Node) -> str:
        if n.op is Op.INPUT:
            where = "process image input (saturated)" if not n.is_bool else "process image"
        elif n.block is None:
            where = "top level"
        else:
            where = f"block {n.block.name}"
        q = self.qcomment(n)
        return f"from {where}" + (f"; {q}" if q else "")

    def _node_comment(self, n: Node) -> str:
        parts = []
        if n.op is Op.STATE:
            parts.append(f"{n.attrs['state'].name} at the start of the scan")
        doc = n.attrs.get("doc")
        if isinstance(doc, str) and doc:
            parts.append(ascii_flat(doc))
        q = self.qcomment(n)
        if q:
            parts.append(q)
        return "; ".join(parts)

    def _state_comment(self, st) -> str:
        parts = ["state"]
        if st.doc:
            parts.append(ascii_flat(st.doc))
        q = self.qcomment(st.type)
        if q:
            parts.append(q)
        return "; ".join(parts)

    def top_pou(self) -> Pou:
        p = self.p
        self.ctx = ctx = _Ctx(None)
        sec_in, sec_out, sec_var, sec_temp = (Section("input"), Section("output"),
                                              Section("var"), Section("temp"))
        for n in p.inputs:
            name = self.in_names[n.id]
            sec_in.vars.append(Var(name, "BOOL" if n.is_bool else "DINT",
                                   comment=self._io_comment(n.attrs["name"], n)))
        for k, (_, n, doc) in enumerate(p.outputs):
            sec_out.vars.append(Var(self.out_names[k], self.vtype(n),
                                    comment=self._out_comment(doc, n)))
        sec_out.vars.append(Var("SatFlags", self.sat_type,
                                comment="overflow flag of each saturation site (latched)"))
        sec_out.vars.append(Var("OVERFLOW", "BOOL", comment="OR of SatFlags"))
        for st in p.program_states:
            sec_var.vars.append(Var(self.state_names[id(st)], self.vtype(st.type),
                                    self.init_value(st.type, st.init),
                                    self._state_comment(st)))
        for b in p.blocks:
            sec_var.vars.append(Var(self.inst[b.name], FbType(self.pnames[b.name]),
                                    comment=f"block {b.name}"))
        # input stage and program-level state reads first
        self.emit(self.sx.comment("input stage: every numeric input saturates to its "
                                  "declared range"))
        for n in p.inputs:
            if n.is_bool:
                ctx.expr[n.id] = self.sx.local(self.in_names[n.id])
                continue
            sec_temp.vars.append(Var(self.names[n.id], self.num, comment=self.qcomment(n)))
            self.node(n)
        for st in p.program_states:
            n = st.read
            if n.id not in self.in_place:
                sec_temp.vars.append(Var(self.names[n.id], self.vtype(n),
                                         comment=self._node_comment(n)))
            self.node(n)
        called: set[str] = set()
        for n in p.nodes:
            if n.block is None:
                if n.op in (Op.INPUT, Op.CONST) or n.id in ctx.expr:
                    continue
                if n.id not in self.no_var:
                    sec_temp.vars.append(Var(self.names[n.id], self.vtype(n),
                                             comment=self._node_comment(n)))
                self.node(n)
            elif n.block.name not in called:
                called.add(n.block.name)
                self.call_block(n.block)
        for b in p.blocks:
            if b.name not in called:
                self.call_block(b)
        self.emit(self.sx.comment("outputs"))
        for k, (_, n, _) in enumerate(p.outputs):
            self.emit(f"{self.sx.local(self.out_names[k])} := {self.ref(n)};")
        if p.program_states:
            self.emit(self.sx.comment("program-level states: the values for the next scan"))
        for st in p.program_states:
            self.emit(f"{self.sx.local(self.state_names[id(st)])} := {self.ref(st.next)};")
        self.emit(self.sx.comment("OVERFLOW: any saturation site has limited its value"))
        ov, si = self.sx.local("OVERFLOW"), self.sx.local("SiteIndex")
        self.emit(f"{ov} := FALSE;")
        self.emit(f"FOR {si} := 0 TO {max(len(p.sites), 1) - 1} DO")
        self.emit(f"{self.sx.indent}{ov} := {ov} OR {self.sx.sat_flag(si)};")
        self.emit("END_FOR;")
        sec_temp.vars.append(Var("SiteIndex", "INT", comment="loop index"))
        sec_temp.vars += ctx.temps
        tabs = self.tables_used([n for n in p.nodes if n.block is None])
        sec_const = Section("constant", [self.table_var(t) for t in tabs])
        scal = [f"  {k}: {ascii_flat(v)}" for k, v in sorted(p.scaling.items())]
        extra = (("Process image scaling (real value = raw / 2**q):", *scal) if scal else ())
        hdr = self.header(f"FUNCTION_BLOCK {self.pnames['(top)']}: controller {p.name}, "
                          f"the process image interface", doc=p.doc, extra=extra)
        sections = [s for s in (sec_in, sec_out, sec_var, sec_const, sec_temp) if s.vars]
        uses = [self.pnames[b.name] for b in p.blocks]
        if self.uses_sqrt and any(n.op is Op.SQRT and n.block is None for n in p.nodes):
            uses.insert(0, self.pnames["(isqrt)"])
        return Pou("function_block", self.pnames["(top)"], hdr, sections, ctx.lines,
                   role="top", uses=uses)

    def _io_comment(self, name: str, n: Node) -> str:
        parts = []
        doc = n.attrs.get("doc") or ""
        unit = n.attrs.get("unit") or ""
        if doc:
            parts.append(ascii_flat(doc) + (f" [{ascii_flat(unit)}]" if unit else ""))
        if not n.is_bool:
            sc = self.p.scaling.get(name)
            parts.append(f"raw = {ascii_flat(sc)}" if sc else f"raw = value * 2**{n.type.frac}")
            t = n.type
            parts.append(f"declared [{comment_real(t.real_lo)}, {comment_real(t.real_hi)}]")
        return "; ".join(parts)

    def _out_comment(self, doc: str, n: Node) -> str:
        parts = [ascii_flat(doc)] if doc else []
        if not n.is_bool:
            if self.real:
                parts.append("REAL value")
            else:
                parts.append(f"raw = value * 2**{n.type.frac}")
        return "; ".join(parts)

    def call_block(self, b) -> None:
        inst = self.sx.local(self.inst[b.name])
        args = [f"{self.names[nid]} := {self.ref(n)}" for nid, n in self.ins[b.name].items()]
        if self.block_sites[b.name]:
            args.append(f"SatFlags := {self.sx.local('SatFlags')}")
        eq = b.equations if b.equations.lstrip().startswith("MODEL.md") else \
            f"MODEL.md {b.equations}"
        self.emit(self.sx.comment(f"block {b.name}" + (f": {eq}" if b.equations else "")))
        if b.rated:
            ms = getattr(self.p.target, "default_period_ms", 10.0)
            self.emit(self.sx.comment(
                f"slot {b.phase} of {b.period}: runs every {b.period * ms:g} ms, at "
                f"{b.phase * ms:g} ms into the frame; its outputs hold in between"))
            self.emit(f"IF {self.ref(b.run)} THEN")
            self.ctx.level += 1
        if not args:
            self.emit(f"{inst}();")
        else:
            self.emit(f"{inst}(")
            for k, a in enumerate(args):
                self.emit(f"{self.sx.indent}{a}{',' if k < len(args) - 1 else ');'}")
        if b.rated:
            self.ctx.level -= 1
            self.emit("END_IF;")
        for nid in self.outs[b.name]:
            self.ctx.expr[nid] = f"{inst}.{self.names[nid]}"

    def isqrt_pou(self) -> Pou:
        """floor(sqrt(N)) as ``ir.isqrt_plc``: a tangent-line guess chosen by a binary IF
        cascade over the octave pairs, ``ISQRT_NEWTON_STEPS`` Newton steps and one
        correction; straight-line, no loop."""
        L = self.sx.local
        fname = self.pnames["(isqrt)"]
        ind = self.sx.indent
        n, y = L("N"), L("Y")
        body = [f"IF {n} <= 0 THEN", f"{ind}{y} := 0;", "ELSE"]

        def cascade(lo: int, hi: int, depth: int) -> None:
            pad = ind * depth
            if lo == hi:
                c, d = ISQRT_LEAVES[lo - 1]
                body.append(f"{pad}{y} := {c} + {n} / {d};")
                return
            mid = (lo + hi) // 2
            body.append(f"{pad}IF {n} < {4 ** mid} THEN")
            cascade(lo, mid, depth + 1)
            body.append(f"{pad}ELSE")
            cascade(mid + 1, hi, depth + 1)
            body.append(f"{pad}END_IF;")

        body.append(ind + self.sx.comment("guess: the tangent of sqrt inside the octave pair "
                                          "4**(j-1) <= N < 4**j, never below the root"))
        cascade(1, 16, 1)
        body.append(ind + self.sx.comment(f"{ISQRT_NEWTON_STEPS} Newton steps, then the "
                                          f"root or one more"))
        body += [f"{ind}{y} := ({y} + {n} / {y}) / 2;"] * ISQRT_NEWTON_STEPS
        body += [ind + self.sx.comment("Y * Y > N (without forming Y * Y): one too many"),
                 f"{ind}IF {n} / {y} < {y} THEN",
                 f"{ind * 2}{y} := {y} - 1;",
                 f"{ind}END_IF;",
                 "END_IF;",
                 f"{self.sx.local(fname)} := {y};"]
        hdr = self.header(f"FUNCTION {fname}: integer square root, floor(sqrt(N)) for N in "
                          f"[0, 2147483647]",
                          doc=f"As ir.isqrt_plc: a tangent-line guess from a binary compare "
                              f"cascade, {ISQRT_NEWTON_STEPS} integer Newton steps "
                              f"Y := (Y + N / Y) / 2 and one correction; exact, no loop.")
        secs = [Section("input", [Var("N", "DINT", comment=">= 0")]),
                Section("temp", [Var("Y", "DINT", comment="the root")])]
        return Pou("function", fname, hdr, secs, body, return_type="DINT", role="isqrt")

    def pous(self) -> list[Pou]:
        """The POUs in declaration order (every POU before its users)."""
        out = []
        if self.uses_sqrt:
            out.append(self.isqrt_pou())
        out += [self.block_pou(b) for b in self.p.blocks]
        out.append(self.top_pou())
        return out

    # -- interface facts the wrappers need ---------------------------------------------------
    def io(self):
        """(inputs, outputs): lists of (name, type) of the top FB's process image."""
        ins = [(self.in_names[n.id], "BOOL" if n.is_bool else "DINT") for n in self.p.inputs]
        outs = [(self.out_names[k], self.vtype(n)) for k, (_, n, _) in
                enumerate(self.p.outputs)]
        return ins, outs


def ascii_flat(s: str) -> str:
    return " ".join(ascii_text(str(s)).split())
