"""The signals of a program under construction: ``Sig`` (one IR node, with Python's
operators), ``StateSig`` (a state's value at the start of the scan, and its next value) and
``TableRef`` (a constant table indexed by a signal). Every operation calls back into its
``ProgramBuilder`` (``dsl.builder``), which analyses and creates the node."""

from __future__ import annotations

from firmware_model.fixed.ir import (
    FixedPointError,
    Node,
    Op,
    State,
    Table,
)

__all__ = ["Sig", "StateSig", "TableRef", "select"]


class Sig:
    """A signal of the program under construction (wraps one IR node)."""

    __slots__ = ("node", "b")

    def __init__(self, node: Node, builder):
        self.node = node
        self.b = builder

    # -- introspection --
    @property
    def type(self):
        return self.node.type

    @property
    def frac(self) -> int:
        return self.node.type.frac

    @property
    def real_range(self) -> tuple[float, float]:
        t = self.node.type
        return (t.lo * 2.0**-t.frac, t.hi * 2.0**-t.frac)

    def named(self, name: str) -> Sig:
        """Give the node a name (kept as the variable name in the generated code)."""
        self.node.name = name
        return self

    # -- arithmetic --
    def _coerce(self, other) -> Sig:
        if isinstance(other, Sig):
            return other
        if isinstance(other, (int, float)):
            return self.b.const(float(other))
        return NotImplemented

    def __add__(self, other):
        o = self._coerce(other)
        return NotImplemented if o is NotImplemented else self.b._addsub(Op.ADD, self, o)

    def __radd__(self, other):
        return self._coerce(other).__add__(self)

    def __sub__(self, other):
        o = self._coerce(other)
        return NotImplemented if o is NotImplemented else self.b._addsub(Op.SUB, self, o)

    def __rsub__(self, other):
        return self._coerce(other).__sub__(self)

    def __mul__(self, other):
        o = self._coerce(other)
        return NotImplemented if o is NotImplemented else self.b._mul(self, o)

    def __rmul__(self, other):
        return self._coerce(other).__mul__(self)

    def __truediv__(self, other):
        o = self._coerce(other)
        return NotImplemented if o is NotImplemented else self.b._div(self, o)

    def __rtruediv__(self, other):
        return self._coerce(other).__truediv__(self)

    def __neg__(self):
        return self.b._unary(Op.NEG, self)

    def __abs__(self):
        return self.b._unary(Op.ABS, self)

    # -- comparisons (BOOL signals) --
    def _cmp(self, rel, other):
        o = self._coerce(other)
        return self.b._cmp(rel, self, o)

    def __lt__(self, other):
        return self._cmp("lt", other)

    def __le__(self, other):
        return self._cmp("le", other)

    def __gt__(self, other):
        return self._cmp("gt", other)

    def __ge__(self, other):
        return self._cmp("ge", other)

    def eq(self, other):
        return self._cmp("eq", other)

    def ne(self, other):
        return self._cmp("ne", other)

    # Booleans
    def __and__(self, other):
        return self.b._bool(Op.AND, self, other)

    def __or__(self, other):
        return self.b._bool(Op.OR, self, other)

    def __invert__(self):
        return self.b._bool(Op.NOT, self)

    __hash__ = object.__hash__

    def clamp(self, lo: float, hi: float, frac: int | None = None) -> Sig:
        """Declare the real range [lo, hi]: a saturation site where the analysed interval
        exceeds it (the value saturates and the overflow bit latches)."""
        return self.b._cast(self, lo, hi, frac)

    def to(self, frac: int) -> Sig:
        """Rescale to ``frac`` fraction bits, keeping the analysed range (no saturation)."""
        lo, hi = self.real_range
        return self.b._cast(self, lo, hi, frac, declared=False)

    def __repr__(self) -> str:
        return f"Sig({self.node.text()})"

    def __bool__(self):
        raise FixedPointError("a Sig has no Python truth value; use select() for a choice "
                              "that depends on a signal")


class StateSig(Sig):
    """The value of a state at the start of the scan; ``next`` sets its value for the next."""

    __slots__ = ("state",)

    def __init__(self, node: Node, builder, state: State):
        super().__init__(node, builder)
        self.state = state

    def next(self, value: Sig) -> None:
        st = self.state
        if st.next is not None:
            raise FixedPointError(f"state {st.name!r}: next value set twice")
        enable = self.b._enable
        blk = st.block
        if blk is not None and blk.rated and getattr(blk, "enable", None) is enable:
            enable = None  # the block runs only while the enable is TRUE (builder.block)
        if enable is not None:
            # inside an enabled section the state keeps its value while the enable is FALSE
            value = select(enable, value, self)
        if st.type.is_bool:
            if not value.node.is_bool:
                raise FixedPointError(f"state {st.name!r} is BOOL, got {value.node.text()}")
            node = value.node
        else:
            lo, hi = st.type.lo * 2.0**-st.type.frac, st.type.hi * 2.0**-st.type.frac
            node = self.b._cast(value, lo, hi, st.type.frac, what=f"next value of {st.name}").node
        if st.block is not None and node.block is not st.block and node.block is not None:
            # a value computed in an earlier block is passed in as an input: fine
            if self.b._block_index(node.block) > self.b._block_index(st.block):
                raise FixedPointError(f"state {st.name!r} of block {st.block.name!r} cannot "
                                      f"take a value of the later block {node.block.name!r}")
        st.next = node


class TableRef:
    """A constant table; ``t[i]`` looks an element up with an integer signal ``i``."""

    def __init__(self, table: Table, builder, shape: tuple[int, ...]):
        self.table = table
        self.b = builder
        self.shape = shape

    def __getitem__(self, index: Sig) -> Sig:
        return self.b._lookup(self.table, index)


def select(cond: Sig, if_true: Sig | float, if_false: Sig | float) -> Sig:
    """``if_true`` when cond is TRUE, else ``if_false`` (IEC SEL(cond, if_false, if_true))."""
    if not cond.node.is_bool:
        raise FixedPointError(f"select: the condition must be BOOL, got {cond.node.text()}")
    b = cond.b
    t = if_true if isinstance(if_true, Sig) else b.const(float(if_true))
    f = if_false if isinstance(if_false, Sig) else b.const(float(if_false))
    if t.node.is_bool and f.node.is_bool:
        # Boolean select: (c AND t) OR (NOT c AND f)
        return (cond & t) | (~cond & f)
    return b._pick(Op.SEL, (f, t), cond=cond)
