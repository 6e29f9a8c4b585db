"""The base of the IR back ends: one handler per ``ir.Op``, and the template of a schedule.

Two layers (as Amaranth's ``hdl/_xfrm.py``: a visitor with one abstract ``on_<Node>`` each):

* :class:`OpVisitor`: one abstract ``on_<op>`` per :class:`~firmware_model.fixed.ir.Op`
  (``on_add`` for ``Op.ADD``, named by the op's value) and ``visit(n)``, the dispatch. A
  visitor that lacks a handler fails loudly, naming the op: at class definition (a subclass
  of ``OpVisitor`` that leaves one abstract is refused) and at first use (a visitor is
  checked against the members of ``Op`` when it is created, so an op added later, even to a
  class defined before it, cannot be skipped silently). The ST emitter
  (``codegen.emitter.IrEmitter``) is one; ``cost`` and the range analysis could be.
* :class:`Backend`: the straight-line back ends (Python, C, numpy). ``source()`` is the
  template method: every node in dataflow order (its statement, then its saturation site),
  the state commits, the outputs, the epilogue. The handlers here implement the integer
  semantics of ``ir`` once, with the operand formats of ``lowering`` (``operand_formats``,
  ``result_shift``, ``shared_scalings``: not recomputed); a back end supplies only the
  spelling: literals (``lit``, ``bound``), scaling (``scale``), division (``divide``),
  saturation (``saturate``), assignment (``assign``, ``store``), the expression templates of
  the ops (``FMT``, ``str.format`` templates as cantools' ``*_FMT``) and the frame around the
  statements (``frame``). The float modes of the Python executor are subclasses of its fixed
  back end (``backends.python``).

Nothing here changes a value: the back ends are bit-identical to each other
(``tests/test_c_backend.py``, ``tests/test_batch.py``, ``tests/test_backends.py``).
"""

from __future__ import annotations

import abc

from firmware_model.fixed.ir import Node, Op, Program, known_sign, scale
from firmware_model.fixed.lowering import (
    operand_formats,
    pre_limited,
    result_shift,
    shared_scalings,
)

__all__ = ["OpVisitor", "Backend", "ProgramInspection", "MissingHandler", "handler_name",
           "missing_handlers", "REL"]

#: The relations of CMP as C and Python spell them (the ST's are ``codegen.emitter``'s).
REL = {"lt": "<", "le": "<=", "gt": ">", "ge": ">=", "eq": "==", "ne": "!="}


class MissingHandler(NotImplementedError):
    """A visitor has no ``on_<op>`` for an IR op: the message names the op and the class."""


def handler_name(op) -> str:
    """The visitor method of an op: ``on_`` and the op's value (``Op.ADD`` -> ``on_add``)."""
    return f"on_{op.value}"


def missing_handlers(cls: type) -> list:
    """The members of ``Op`` that ``cls`` has no concrete handler for."""
    out = []
    for op in Op:
        fn = getattr(cls, handler_name(op), None)
        if fn is None or getattr(fn, "__isabstractmethod__", False):
            out.append(op)
    return out


def _refuse(cls: type, ops: list) -> MissingHandler:
    names = ", ".join(f"Op.{op.name} ({handler_name(op)})" for op in ops)
    return MissingHandler(f"{cls.__module__}.{cls.__qualname__} has no handler for the IR "
                          f"op(s) {names}: every back end implements one on_<op> per ir.Op "
                          f"(firmware_model/fixed/backends/base.py)")


class OpVisitor(abc.ABC):
    """One abstract ``on_<op>`` per ``ir.Op``; ``visit(n)`` calls the one of ``n.op``."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        missing = missing_handlers(cls)
        if missing:
            raise _refuse(cls, missing)

    def __new__(cls, *args, **kwargs):
        missing = missing_handlers(cls)   # an op added after the class was defined
        if missing:
            raise _refuse(cls, missing)
        return super().__new__(cls)

    def visit(self, n: Node):
        handler = getattr(self, handler_name(n.op), None)
        if handler is None:
            raise MissingHandler(f"{type(self).__qualname__}: no handler for IR op "
                                 f"{n.op.name} ({n.op.value!r}) in {n.text()}")
        return handler(n)

    # -- one per ir.Op (the op docstrings of ir.Op are the specification) --------------------
    @abc.abstractmethod
    def on_const(self, n: Node): """``Op.CONST``."""

    @abc.abstractmethod
    def on_input(self, n: Node): """``Op.INPUT``."""

    @abc.abstractmethod
    def on_state(self, n: Node): """``Op.STATE``."""

    @abc.abstractmethod
    def on_add(self, n: Node): """``Op.ADD``."""

    @abc.abstractmethod
    def on_sub(self, n: Node): """``Op.SUB``."""

    @abc.abstractmethod
    def on_neg(self, n: Node): """``Op.NEG``."""

    @abc.abstractmethod
    def on_mul(self, n: Node): """``Op.MUL``."""

    @abc.abstractmethod
    def on_div(self, n: Node): """``Op.DIV``."""

    @abc.abstractmethod
    def on_sqrt(self, n: Node): """``Op.SQRT``."""

    @abc.abstractmethod
    def on_abs(self, n: Node): """``Op.ABS``."""

    @abc.abstractmethod
    def on_min(self, n: Node): """``Op.MIN``."""

    @abc.abstractmethod
    def on_max(self, n: Node): """``Op.MAX``."""

    @abc.abstractmethod
    def on_limit(self, n: Node): """``Op.LIMIT``."""

    @abc.abstractmethod
    def on_sel(self, n: Node): """``Op.SEL``."""

    @abc.abstractmethod
    def on_cmp(self, n: Node): """``Op.CMP``."""

    @abc.abstractmethod
    def on_and(self, n: Node): """``Op.AND``."""

    @abc.abstractmethod
    def on_or(self, n: Node): """``Op.OR``."""

    @abc.abstractmethod
    def on_not(self, n: Node): """``Op.NOT``."""

    @abc.abstractmethod
    def on_cast(self, n: Node): """``Op.CAST``."""

    @abc.abstractmethod
    def on_lookup(self, n: Node): """``Op.LOOKUP``."""

    @abc.abstractmethod
    def on_b2i(self, n: Node): """``Op.B2I``."""


class Backend(OpVisitor):
    """A program written as one straight-line step function: the template and the integer
    semantics; subclasses spell them (see the module docstring)."""

    #: The expression of each op whose statement is one expression: ``{0}``, ``{1}``, ``{2}``
    #: are the operands (brought to ``lowering.operand_formats``), ``{rel}`` CMP's relation,
    #: ``{table}`` LOOKUP's table. The C-family defaults; a back end overrides what it spells
    #: otherwise.
    FMT: dict = {
        Op.ADD: "{0} + {1}", Op.SUB: "{0} - {1}", Op.NEG: "-{0}", Op.MUL: "{0} * {1}",
        Op.LOOKUP: "TAB_{table}[{0}]",
    }
    #: Whether a scaling that several operand positions ask for is computed once, at its
    #: first use (``lowering.shared_scalings`` over the whole step function).
    share_scalings = True

    def __init__(self, prog: Program):
        self.p = prog
        self.lines: list[str] = []
        self.names = self.variable_names(prog)
        self.tmp = 0
        self.shared = {(i, q) for _, i, q in shared_scalings(prog, pou=None)} \
            if self.share_scalings else set()
        self.done: dict[tuple[int, int], str] = {}
        #: statement nesting inside the slot of a rated block
        self.level = 0
        #: nodes whose variable is declared before their slot (holds), set with ``store``
        self.preloaded: set[int] = set()

    # -- the template ----------------------------------------------------------------------
    def source(self) -> str:
        """The schedule: every node in order (statement, then saturation site), the state
        commits, the outputs, the epilogue, inside the back end's ``frame``. A rated block
        (``ir`` module docstring, "Rates") is written inside ``open_slot``/``close_slot``:
        its holds are read from storage before it, and stored with its states' commits at
        its end."""
        p = self.p
        cur = None
        for n in p.nodes:
            if n.block is not cur:
                if cur is not None and cur.rated:
                    self.end_slot(cur)
                if n.block is not None and n.block.rated:
                    self.begin_slot(n.block)
                cur = n.block
            self.node(n)
        if cur is not None and cur.rated:
            self.end_slot(cur)
        for st in p.states:
            if st.block is not None and st.block.rated:
                continue  # committed at the end of its slot
            self.store(f"S[{st.index}]", self.commit_value(self.ref(st.next)))
        for k, (_, n, _) in enumerate(p.outputs):
            self.store(f"O[{k}]", self.commit_value(self.ref(n)))
        self.epilogue()
        return self.frame(self.lines)

    def begin_slot(self, b) -> None:
        """Before a rated block: its holds from storage, then the IF on its ``run``."""
        for h in b.holds:
            self.assign(self.names[h.node.id], f"S[{h.index}]")
            self.preloaded.add(h.node.id)
        self._outer_done = dict(self.done)
        self.open_slot(self.ref(b.run), b)
        self.level += 1

    def end_slot(self, b) -> None:
        """The end of a rated block's slot: its states' commits and its holds stored."""
        for st in b.states:
            self.slot_store(f"S[{st.index}]", self.ref(st.next), b)
        for h in b.holds:
            self.slot_store(f"S[{h.index}]", self.names[h.node.id], b, hold=True)
        self.level -= 1
        self.close_slot(b)
        # a scaling first computed inside the slot does not exist outside it
        self.done = self._outer_done

    def slot_store(self, target: str, expr: str, b, hold: bool = False) -> None:
        """A commit at the end of a rated block's slot (a state's next value, or a hold)."""
        self.store(target, self.commit_value(expr))

    def open_slot(self, cond: str, b) -> None:
        """The head of the conditional statement of a rated block (Python's ``if``)."""
        self.emit(f"if {cond}:  # block {b.name}: every {b.period} scans, slot {b.phase}")

    def close_slot(self, b) -> None:
        """The end of that statement (nothing in Python)."""

    def node(self, n: Node) -> None:
        self.visit(n)
        if n.site is not None and not self.limits_before_scaling(n):
            t = n.type
            self.saturate(self.names[n.id], self.bound(t.lo, t.frac), self.bound(t.hi, t.frac),
                          n.site)
        self.after(n)

    def limits_before_scaling(self, n: Node) -> bool:
        """A CAST site that scales up saturates before its scaling, in ``on_cast``."""
        return pre_limited(n)

    def after(self, n: Node) -> None:
        """What follows each node's statement (the Python executor's trace)."""

    def epilogue(self) -> None:
        """Statements after the outputs (``return O``)."""

    # -- the spelling (a back end supplies these) ------------------------------------------
    def variable_names(self, prog: Program) -> dict[int, str]:
        return {n.id: f"v{n.id}" for n in prog.nodes}

    def emit(self, s: str) -> None:
        self.lines.append("    " * (1 + self.level) + s)

    @abc.abstractmethod
    def frame(self, lines: list[str]) -> str:
        """The whole source: head, the statement lines, foot."""

    @abc.abstractmethod
    def lit(self, v: int) -> str:
        """An integer literal inside an expression."""

    def bound(self, raw: int, frac: int) -> str:
        """A saturation or LIMIT bound (raw units of a value with ``frac`` fraction bits)."""
        return self.lit(raw)

    @abc.abstractmethod
    def scale(self, x: str, d: int, sign: int) -> str:
        """``ir.scale(x, d)`` of the variable x whose declared range has ``ir.known_sign``
        ``sign`` (d != 0)."""

    @abc.abstractmethod
    def divide(self, x: str, y: str, n: Node) -> str:
        """``ir.trunc_div(x, y)`` for DIV node n (x, y its scaled operands)."""

    @abc.abstractmethod
    def saturate(self, v: str, lo: str, hi: str, site: int | None) -> None:
        """Limit the variable v to [lo, hi]; latch ``F[site]`` when it changes (a site)."""

    def assign(self, v: str, expr: str) -> None:
        """Declare (where the language does) and set the variable v."""
        self.store(v, expr)

    def store(self, target: str, expr: str) -> None:
        """Set an existing variable or storage element."""
        self.emit(f"{target} = {expr}")

    def commit_value(self, expr: str) -> str:
        """A state's next value or an output as it is stored."""
        return expr

    def read_input(self, k: int, n: Node) -> str:
        return f"I[{k}]"

    def rounded(self, expr: str) -> str:
        """The result of an inexact arithmetic op (the real32 mode rounds it)."""
        return expr

    def temp(self, expr: str) -> str:
        """A fresh temporary set to expr; its name."""
        t = f"t{self.tmp}"
        self.tmp += 1
        self.assign(t, expr)
        return t

    # -- operands ----------------------------------------------------------------------------
    def ref(self, n: Node) -> str:
        """How an operand is read as it is: a constant as a literal, else its variable."""
        if n.op is Op.CONST:
            return self.const(n)
        return self.names[n.id]

    def const(self, n: Node) -> str:
        return self.lit(n.attrs["value"])

    def scaled(self, a: Node, q: int | None) -> str:
        """Operand a brought to frac q (``ir.scale``; None: as it is). A constant is scaled
        when it is written; a scaling in ``shared`` is computed once, at its first use."""
        if q is None or a.is_bool:
            return self.ref(a)
        d = q - a.type.frac
        if a.op is Op.CONST:
            return self.lit(scale(a.attrs["value"], d))
        v = self.ref(a)
        if d == 0:
            return v
        key = (a.id, q)
        if key not in self.shared:
            return self.scale(v, d, known_sign(a.type))
        if key not in self.done:
            self.done[key] = f"s{a.id}_{q}" if q >= 0 else f"s{a.id}_m{-q}"
            self.assign(self.done[key], self.scale(v, d, known_sign(a.type)))
        return self.done[key]

    def constant_operand(self, n: Node, k: int) -> int | None:
        """The raw value of n's operand k as the op reads it (scaled), if it is a constant."""
        a = n.args[k]
        if a.op is not Op.CONST or a.is_bool:
            return None
        q = operand_formats(n)[k]
        return a.attrs["value"] if q is None else scale(a.attrs["value"], q - a.type.frac)

    def operands(self, n: Node) -> list[str]:
        """n's operands in the formats of ``lowering.operand_formats``."""
        return [self.scaled(a, q) for a, q in zip(n.args, operand_formats(n))]

    def expr(self, n: Node, **fields) -> str:
        return self.FMT[n.op].format(*self.operands(n), **fields)

    def set(self, n: Node, expr: str) -> None:
        if n.id in self.preloaded:
            self.store(self.names[n.id], expr)
        else:
            self.assign(self.names[n.id], expr)

    # -- the ops (integer semantics of ir) ---------------------------------------------------
    def on_const(self, n: Node) -> None:
        """Constants are literals where they are used."""

    def on_input(self, n: Node) -> None:
        self.set(n, self.read_input(self.p.inputs.index(n), n))

    def on_state(self, n: Node) -> None:
        self.set(n, f"S[{n.attrs['state'].index}]")

    def exact(self, n: Node) -> None:
        """An op whose result is its template over the formatted operands."""
        self.set(n, self.expr(n))

    def inexact(self, n: Node) -> None:
        """As ``exact``, for an op a float mode rounds (``rounded``)."""
        self.set(n, self.rounded(self.expr(n)))

    on_neg = on_abs = on_min = on_max = on_sel = exact
    on_and = on_or = on_not = on_b2i = exact
    on_add = on_sub = on_sqrt = inexact

    def on_cmp(self, n: Node) -> None:
        self.set(n, self.expr(n, rel=REL[n.attrs["rel"]]))

    def on_lookup(self, n: Node) -> None:
        self.set(n, self.expr(n, table=n.attrs["table"].name))

    def on_limit(self, n: Node) -> None:
        """The operand, limited (not a site: no flag)."""
        lo, hi = n.attrs["bounds"]
        v = self.names[n.id]
        self.set(n, self.operands(n)[0])
        self.saturate(v, self.bound(lo, n.type.frac), self.bound(hi, n.type.frac), None)

    def on_mul(self, n: Node) -> None:
        """``scale(scale(a, -sa) * scale(b, -sb), -post)``; a product by a constant +-1 is a
        copy or a negation."""
        a, b = n.args
        x, y = self.operands(n)
        d = result_shift(n)
        if d:
            sign = known_sign(a.type) * known_sign(b.type)
            self.set(n, self.scale(self.temp(self.FMT[Op.MUL].format(x, y)), d, sign))
            return
        raw = self.constant_operand(n, 1)
        if raw in (1, -1):
            self.set(n, x if raw == 1 else self.FMT[Op.NEG].format(x))
            return
        self.set(n, self.FMT[Op.MUL].format(x, y))

    def on_div(self, n: Node) -> None:
        x, y = self.operands(n)
        self.set(n, self.divide(x, y, n))

    def on_cast(self, n: Node) -> None:
        """``scale(a, q - qa)``; a site that scales up limits first, at ``pre_limit``."""
        if not pre_limited(n):
            self.set(n, self.operands(n)[0])
            return
        a = n.args[0]
        lo, hi = n.attrs["pre_limit"]
        t = self.temp(self.ref(a))
        self.saturate(t, self.bound(lo, a.type.frac), self.bound(hi, a.type.frac), n.site)
        self.set(n, self.scale(t, result_shift(n), known_sign(a.type)))


class ProgramInspection:
    """Reading a compiled program's storage in real units; shared by the runtimes of the back
    ends (``python.CompiledProgram``, ``c.CProgram``, ``numpy.NumpyProgram``), which all keep
    ``prog``, ``mode``, ``S``, ``F`` and ``O``."""

    def flagged_sites(self) -> list[Node]:
        """The saturation sites whose overflow bit has latched since the last reset."""
        return [n for n in self.prog.sites if self.F[n.site]]

    def state_real(self, name: str) -> float:
        st = next(s for s in self.prog.states if s.name == name)
        v = self.S[st.index]
        if st.type.is_bool:
            return float(bool(v))
        return v * 2.0**-st.type.frac if self.mode == "fixed" else float(v)

    def set_state_real(self, name: str, value: float) -> None:
        st = next(s for s in self.prog.states if s.name == name)
        if st.type.is_bool:
            self.S[st.index] = bool(value)
        elif self.mode == "fixed":
            raw = int(round(value * 2.0**st.type.frac))
            self.S[st.index] = max(st.type.lo, min(st.type.hi, raw))
        else:
            self.S[st.index] = float(value)

    def output_real(self, k: int) -> float:
        n = self.prog.outputs[k][1]
        v = self.O[k]
        if n.is_bool:
            return float(bool(v))
        return v * 2.0**-n.type.frac if self.mode == "fixed" else float(v)
