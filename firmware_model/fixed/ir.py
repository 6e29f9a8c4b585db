"""The typed dataflow IR of the fixed-point firmware model, and its integer semantics.

This module is the one place where the integer semantics are defined. The Python executor
(``executor``), the range and cost analyses (``analysis``, ``cost``) and the Structured Text
emitters (``codegen``) all implement exactly what is written here.

Values
======
Every signal is a signed 32-bit integer (IEC ``DINT``) ``raw`` standing for the real number
``raw * 2**-frac`` (a Q format with ``frac`` fraction bits, ``frac`` may be negative), or a
Boolean (``BOOL``). The usable raw range is symmetric, ``[-DINT_MAX, DINT_MAX]`` with
``DINT_MAX = 2**31 - 1``: ``-2**31`` never occurs, so ABS and negation never overflow.

Every numeric node carries a :class:`QType`: its Q format and its *declared* raw range
``[lo, hi]``. The declared range is what the node's value is allowed to be. Two kinds exist:

* *derived*: the range is the interval the range analysis computed from the operands (the
  DSL does this at construction). The value can never leave it: no check is emitted;
* *declared*: the program's author narrowed it (a state, an input, ``clamp``). Where the
  analysed interval exceeds it the node is a **saturation site**.

Arithmetic primitives (defined once, here)
==========================================
``trunc_div(a, b)``
    Integer division truncating toward zero (IEC 61131-3 ``DINT / DINT``; Python's ``//``
    floors, so it is not used directly). ``b != 0`` is proven at build time.
``scale(x, n)``
    Multiply by ``2**n``: ``x * 2**n`` for ``n >= 0`` (exact; overflow excluded by the
    analysis), ``trunc_div(x, 2**-n)`` for ``n < 0`` (truncation toward zero). Emitted as a
    multiplication or a division by a power-of-two literal, never as a shift: strict IEC
    allows SHL/SHR on bit strings only, and a shift of a negative DINT rounds toward minus
    infinity where the division truncates toward zero. ``|n| <= 30`` so the literal is a DINT.
``saturate(x, lo, hi)``
    ``LIMIT(lo, x, hi)``. When it changes ``x`` the node's overflow bit latches
    (``SatFlags[site] := TRUE``), like S7's "overflow stored" (ENO/OV) bit; values never wrap.
    It is applied only at saturation sites. Every *intermediate* (the sum before the limit,
    the product before its rescale) is proven to lie in the DINT range at build time, so the
    32-bit arithmetic itself never overflows on any target.

Rounding: every loss of precision (operand pre-scaling, result rescaling, division) truncates
toward zero. Truncation is one DIV instruction on the PLC; rounding to nearest would cost a
compare, a select and an add more per operation (the error it saves is below the fraction
bits the range analysis gives every node; ``analysis`` bounds it).

Node semantics are in the docstrings of :class:`Op` members. Canonical text form of a node
(compared in tests, ``Node.text``)::

    %12 = mul %3, %7 [q=20 lo=-1048576 hi=1048576 pre=(4,5)]

Program structure: a :class:`Program` holds ordered :class:`Block` s (one FUNCTION_BLOCK each
in the generated ST), program-level :class:`State` s (delays across blocks), constant
:class:`Table` s, inputs and outputs. Nodes are created in dataflow order; a block's nodes are
contiguous; a block's states are read and written inside it only.

Rates (multi-rate programs; docs/firmware.md, "The multi-rate program")
=======================================================================
The program runs once per base period (the scan, 10 ms). A block may declare a ``period`` P
(an integer number of scans, P >= 1) and a ``phase`` k (0 <= k < P): it *runs* on the scans
where ``slot_P = k``, ``slot_P`` being a program-level state that counts the scans since reset
modulo P (0 on the first scan; one such counter per distinct P, its next value
``LIMIT(0, SEL(slot_P >= P - 1, slot_P + 1, 0), P - 1)``, ordinary IR nodes). The block's
``run`` is the BOOL node ``slot_P = k`` (top level, before the block); a rated block opened
inside an enabled section (``ProgramBuilder.enabled``) runs in its slot only while the enable
is TRUE: its ``run`` is ``slot_P = k AND enable``. On a scan where ``run`` is FALSE:

* none of its nodes is evaluated, so its saturation sites cannot latch;
* its own states keep their values (their commit is part of the block);
* every value of the block read outside it (by another block, the top level, the next value
  of a state of another owner, an output) is its *hold*: the value it had when the block
  last ran, or, before the block first runs, ``init``: the value the program declared
  (``ProgramBuilder.initial_hold``), else the value of the node's declared range nearest to
  zero (0 when the range contains 0; FALSE for a BOOL). On a scan where the
  block runs, readers see the value just computed. ``Program.holds`` lists them
  (:class:`Hold`); in the generated ST a hold is the FUNCTION_BLOCK's VAR_OUTPUT, which keeps
  its value between calls, with ``init`` as its initial value; in the executor, C and numpy
  back ends it is an element of the state storage after the states (``Hold.index``).

This is realisation (a) of issue 20: phase slots in one cyclic task, with no preemption, so
every back end runs the same straight-line schedule with the rated blocks inside an IF; a
period-1 block (the default) is unconditional and a single-rate program is unchanged.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

__all__ = [
    "DINT_MAX", "MAX_SHIFT", "QType", "BOOL", "Op", "Node", "State", "Table", "Block", "Program",
    "Hold", "hold_init",
    "trunc_div", "scale", "known_sign", "frac_for", "isqrt_plc", "ISQRT_NEWTON_STEPS",
    "ISQRT_LEAVES",
    "FixedPointError", "RangeError", "TableFormatError",
]

DINT_MAX = 2**31 - 1
#: Largest power of two used as a scaling literal (2**30 is the largest that is a DINT).
MAX_SHIFT = 30
#: Fraction bits are kept in this window (2**-40 is far below any physical resolution).
MIN_FRAC, MAX_FRAC = -16, 40


class FixedPointError(ValueError):
    """Base of the errors the DSL raises while building a program."""


class RangeError(FixedPointError):
    """A value cannot be represented: an intermediate exceeds 32 bits, a divisor's range
    contains zero, a square root's operand can be negative..."""


class TableFormatError(FixedPointError):
    """A constant table holds a value outside its declared Q format's range."""


# -- the primitives (the semantics every back end implements) ------------------------------
def trunc_div(a: int, b: int) -> int:
    """Integer division truncating toward zero (IEC DINT division)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def scale(x: int, n: int) -> int:
    """x * 2**n, truncating toward zero for n < 0 (see the module docstring)."""
    if n >= 0:
        return x << n
    d = 1 << -n
    return x // d if x >= 0 else -((-x) // d)


def known_sign(t: QType) -> int:
    """+1 when every value of the declared raw range is >= 0, -1 when every value is <= 0,
    0 otherwise. A back end may then lower ``scale(x, n)`` (n < 0) to an arithmetic shift
    (``x >> -n`` for +1, ``-((-x) >> -n)`` for -1): for a known sign the shift *is* the
    truncation toward zero defined above, so the result is the same integer. The Python
    back ends (``backends.python``, ``backends.numpy``) do; the ST emitters do not (no
    shifts on signed types in strict IEC)."""
    if t.is_bool:
        return 0
    if t.lo >= 0:
        return 1
    if t.hi <= 0:
        return -1
    return 0


def frac_for(magnitude: float, cap: int = MAX_FRAC) -> int:
    """The most fraction bits with which ``magnitude`` (a real bound) still fits a DINT."""
    if magnitude <= 0.0:
        return cap
    f = 30 - math.floor(math.log2(magnitude))
    while f > MIN_FRAC and math.ceil(magnitude * 2.0**f) > DINT_MAX:
        f -= 1
    while f < cap and math.ceil(magnitude * 2.0 ** (f + 1)) <= DINT_MAX:
        f += 1
    return max(MIN_FRAC, min(cap, f))


#: Integer Newton steps of ``isqrt_plc`` after its tangent-line guess.
ISQRT_NEWTON_STEPS = 2


def _isqrt_leaves() -> tuple[tuple[int, int], ...]:
    """Per octave pair j = 1..16 (4**(j-1) <= n < 4**j): the guess y0 = c + n / d, the
    tangent of sqrt at m = 2 * 4**(j-1) with c = ceil(sqrt(m) / 2), d = floor(2 sqrt(m))."""
    out = []
    for j in range(1, 17):
        m = 2 * 4 ** (j - 1)
        c = math.isqrt(m // 4)
        while 4 * c * c < m:
            c += 1
        out.append((c, math.isqrt(4 * m)))
    return tuple(out)


#: (c_j, d_j) of the guess of ``isqrt_plc``, j = 1..16.
ISQRT_LEAVES = _isqrt_leaves()


def isqrt_plc(n: int) -> int:
    """floor(sqrt(n)) for 0 <= n <= DINT_MAX, the way the generated ST computes it.

    1. n <= 0 gives 0.
    2. A four-level IF cascade over the thresholds 4, 16, ..., 4**15 finds j, the least
       integer with n < 4**j, and the guess is ``y0 = c_j + n / d_j`` (``ISQRT_LEAVES``): the
       tangent of sqrt at m = 2 * 4**(j-1), the point that minimises its largest relative
       error over [4**(j-1), 4**j) (3 / (2 sqrt 2) - 1 = 6.1 %). A tangent of a concave
       function lies above it; c_j is rounded up and d_j down, and the truncating division
       loses less than 1, so y0 >= floor(sqrt(n)).
    3. ``ISQRT_NEWTON_STEPS`` (2) integer Newton steps y := (y + n / y) / 2, truncating. The
       relative error goes 0.061 -> 1.9e-3 -> 1.7e-6 (e -> e^2 / (2 (1 + e))), so for
       n < 2**31 the result is floor(sqrt(n)) or one more (never less: the integer AM-GM
       inequality).
    4. One correction: IF n / y < y THEN y := y - 1 (n / y < y is y * y > n without forming
       y * y, which overflows DINT at y = 46341).

    17 word instructions on the executed path (``cost.ISQRT_WORD_OPS``), against 27 for the
    earlier power-of-two guess with five Newton steps. Exact: ``tests/test_fixed_isqrt.py``
    checks every k^2 - 1, k^2 and k^2 + 1 of the DINT range and every leaf boundary;
    ``python -m benchmarks.verify_isqrt`` checks all 2**31 values.
    """
    if n <= 0:
        return 0
    j = 1
    while j < 16 and n >= 1 << (2 * j):
        j += 1
    c, d = ISQRT_LEAVES[j - 1]
    y = c + n // d
    for _ in range(ISQRT_NEWTON_STEPS):
        y = (y + n // y) // 2
    if n // y < y:
        y -= 1
    return y


@dataclass(frozen=True)
class QType:
    """Signed 32-bit fixed point: real value = raw * 2**-frac, raw in [lo, hi]."""

    frac: int
    lo: int
    hi: int

    def __post_init__(self):
        if not (-DINT_MAX <= self.lo <= self.hi <= DINT_MAX):
            raise RangeError(f"raw range [{self.lo}, {self.hi}] is not inside the DINT range")

    @property
    def is_bool(self) -> bool:
        return False

    @property
    def lsb(self) -> float:
        return 2.0 ** -self.frac

    @property
    def real_lo(self) -> float:
        return self.lo * self.lsb

    @property
    def real_hi(self) -> float:
        return self.hi * self.lsb

    @property
    def mag(self) -> int:
        return max(-self.lo, self.hi)

    def text(self) -> str:
        return f"q={self.frac} lo={self.lo} hi={self.hi}"

    @classmethod
    def from_real(cls, lo: float, hi: float, frac: int | None = None) -> QType:
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise RangeError(f"bad real range [{lo!r}, {hi!r}]")
        if frac is None:
            frac = frac_for(max(abs(lo), abs(hi)))
        rlo = math.floor(lo * 2.0**frac)
        rhi = math.ceil(hi * 2.0**frac)
        if rlo < -DINT_MAX or rhi > DINT_MAX:
            raise RangeError(f"[{lo!r}, {hi!r}] does not fit a DINT with {frac} fraction bits")
        return cls(frac, rlo, rhi)


class _Bool:
    frac = 0
    lo = 0
    hi = 1
    is_bool = True

    def text(self) -> str:
        return "bool"

    def __repr__(self) -> str:
        return "BOOL"


BOOL = _Bool()


class Op(enum.Enum):
    """The operations. Each member's docstring is its specification."""

    CONST = "const"
    """Constant: ``value`` is the raw integer (the real constant quantised once, rounded to
    nearest, by the DSL; the quantisation error is kept in ``attrs['error']``)."""

    INPUT = "input"
    """Process-image input ``attrs['name']``. Its QType is the declared range; the input
    stage saturates the raw value to it (a saturation site: an out-of-range process image
    value is clamped and flagged, never used as is)."""

    STATE = "state"
    """Read of a state (``attrs['state']``): the value it had at the start of this scan."""

    ADD = "add"
    """a + b. Operands are first brought to the result's frac: ``scale(a, q - qa)``,
    ``scale(b, q - qb)`` (truncating toward zero when q is smaller). The sum of the scaled
    operands lies in the DINT range (proven); it is saturated to the declared range at a
    saturation site."""

    SUB = "sub"
    """a - b, as ADD with the second operand negated."""

    NEG = "neg"
    """-a, in the operand's format scaled to the result's frac (never overflows: the DINT
    range is symmetric)."""

    MUL = "mul"
    """a * b with pre-scaling ``attrs['pre'] = (sa, sb)`` and post-scaling ``attrs['post']``:
    ``scale(scale(a, -sa) * scale(b, -sb), -post)``. On 32-bit targets (S7-1200) post = 0 and
    the pre-shifts are chosen by the range analysis so that the product of the pre-scaled
    operands fits a DINT; a constant operand is pre-scaled when the program is built (its
    literal is already the scaled value). On a LINT target the product is formed in 64 bits,
    pre = (0, 0) and post = qa + qb - q."""

    DIV = "div"
    """a / b: ``trunc_div(scale(a, attrs['num']), scale(b, -attrs['den']))`` with den >= 0.
    The divisor's analysed range excludes zero (after its pre-scaling: |b| >= 1 raw), so the
    division is always defined; a divisor whose range contains zero is refused at build time
    (guard it with MAX/LIMIT first)."""

    SQRT = "sqrt"
    """Square root, truncated: ``isqrt(scale(a, attrs['pre']))`` with ``pre = 2 q - qa``; the
    operand's range is >= 0 (proven). The integer square root is exact: floor(sqrt(n)) for
    every n in [0, DINT_MAX]; the PLC computes it with ``isqrt_plc`` (a guess from a short
    compare cascade, ``ISQRT_NEWTON_STEPS`` Newton steps and one correction, no
    data-dependent loop)."""

    ABS = "abs"
    """|a| (never overflows: the DINT range is symmetric)."""

    MIN = "min"
    """MIN(a, b), operands scaled to the result's frac first."""

    MAX = "max"
    """MAX(a, b), operands scaled to the result's frac first."""

    LIMIT = "limit"
    """LIMIT(lo, a, hi) with constant bounds ``attrs['bounds'] = (lo, hi)`` in the result's
    raw units; the operand is scaled to the result's frac first. Not a saturation site: the
    limit is the algorithm's (a torque limit), not an overflow."""

    SEL = "sel"
    """SEL(g, in0, in1): in1 when the BOOL g is TRUE, else in0 (IEC argument order); in0 and
    in1 are scaled to the result's frac first."""

    CMP = "cmp"
    """Comparison ``attrs['rel']`` in (lt, le, gt, ge, eq, ne) -> BOOL. Both operands are
    scaled to ``attrs['q']`` first (the larger of their fracs when that fits a DINT,
    otherwise the smaller)."""

    AND = "and"
    """Boolean AND."""

    OR = "or"
    """Boolean OR."""

    NOT = "not"
    """Boolean NOT."""

    CAST = "cast"
    """Rescale to another format: ``scale(a, q - qa)``, saturated at a saturation site.
    When the scaling is up (q > qa) a site saturates *before* scaling, to
    ``attrs['pre_limit'] = (ceil(lo / 2**(q-qa)), floor(hi / 2**(q-qa)))`` in the operand's
    raw units, so the scaled value cannot overflow; otherwise it saturates after scaling, to
    the node's declared range."""

    LOOKUP = "lookup"
    """``attrs['table'][a]``: element of a constant table; a is an integer (frac 0) whose
    range lies inside the table's index range (proven)."""

    B2I = "b2i"
    """BOOL to integer 0/1 at frac 0 (``SEL(g, 0, 1)``)."""


@dataclass(eq=False)
class Node:
    """One operation. ``id`` is its position in the program (dataflow order)."""

    id: int
    op: Op
    args: tuple[Node, ...]
    type: QType | _Bool
    block: Block | None
    attrs: dict = field(default_factory=dict)
    #: Set by the DSL: this node is a saturation site (its analysed interval exceeds its
    #: declared range); ``site`` is its index into the overflow flags.
    site: int | None = None
    #: The analysed raw interval before saturation (for a saturation site, wider than type).
    interval: tuple[int, int] = (0, 0)
    #: Bound on |value - ideal real value| from quantisation (``analysis``), in real units.
    err: float = 0.0
    #: A name the author gave (kept in the emitted code as a variable name).
    name: str | None = None
    #: Where the DSL program was when it created the node: its user-code frames, innermost
    #: first, as (file, line) (``dsl`` records it; ``naming`` reads it). Not part of the
    #: node's value or its canonical text.
    origin: tuple | None = None

    @property
    def is_bool(self) -> bool:
        return self.type.is_bool

    def text(self) -> str:
        """Canonical text form (stable; compared by the tests)."""
        parts = ", ".join(f"%{a.id}" for a in self.args)
        head = f"%{self.id} = {self.op.value}"
        if parts:
            head += " " + parts
        attrs = []
        for k in sorted(self.attrs):
            if k in ("error", "doc"):
                continue
            v = self.attrs[k]
            if isinstance(v, (State, Table)):
                v = v.name
            attrs.append(f"{k}={v}")
        if self.site is not None:
            attrs.append(f"site={self.site}")
        if self.name:
            attrs.append(f"name={self.name}")
        extra = (" " + " ".join(attrs)) if attrs else ""
        return f"{head} [{self.type.text()}{extra}]"

    def __repr__(self) -> str:
        return f"<Node {self.text()}>"


@dataclass(eq=False)
class State:
    """A value kept from one scan to the next (a VAR of the block's instance DB)."""

    name: str
    type: QType | _Bool
    init: int
    block: Block | None
    read: Node | None = None
    next: Node | None = None
    doc: str = ""

    @property
    def index(self) -> int:
        return self._index

    def text(self) -> str:
        nxt = f"%{self.next.id}" if self.next is not None else "none"
        owner = self.block.name if self.block is not None else "program"
        return f"state {self.name} [{self.type.text()} init={self.init}] in {owner} next {nxt}"


@dataclass(eq=False)
class Table:
    """A constant table (an ARRAY in the gain DB). ``values`` are raw integers."""

    name: str
    type: QType
    values: tuple[int, ...]
    #: max |quantised - given| over the entries, real units.
    error: float
    doc: str = ""
    source: str = ""
    #: The given real values (what the float modes of the executor use).
    real: tuple[float, ...] = ()

    def text(self) -> str:
        return (f"table {self.name} [{self.type.text()} n={len(self.values)} "
                f"err={self.error:.3g}]")


def hold_init(t) -> int:
    """The raw value a hold has before its block first runs: the value of the declared range
    nearest to zero (0 for a BOOL) (module docstring, "Rates")."""
    if t.is_bool:
        return 0
    return max(t.lo, min(t.hi, 0))


@dataclass(eq=False)
class Hold:
    """A value of a rated block read outside it: kept between the block's runs (module
    docstring, "Rates"). ``index`` is its element of the state storage (after the states)."""

    node: Node
    index: int
    init: int

    def text(self) -> str:
        return f"hold %{self.node.id} init={self.init} at {self.index}"


@dataclass(eq=False)
class Block:
    """A controller block: one FUNCTION_BLOCK in the generated code. ``period`` (scans) and
    ``phase`` are its rate (module docstring, "Rates"); ``run`` is the BOOL node that is TRUE
    on the scans where it runs (None for a period-1 block, which runs on every scan)."""

    name: str
    doc: str = ""
    #: Python source the block mirrors (module path) and MODEL.md equation reference.
    source: str = ""
    equations: str = ""
    nodes: list[Node] = field(default_factory=list)
    states: list[State] = field(default_factory=list)
    period: int = 1
    phase: int = 0
    run: Node | None = None
    holds: list[Hold] = field(default_factory=list)
    #: the DSL's enable (``ProgramBuilder.enabled``) the rated block was opened in, if any:
    #: then ``run`` is its slot AND that enable
    enable: object = None

    @property
    def rated(self) -> bool:
        """Whether the block runs on some scans only (period > 1)."""
        return self.period > 1

    def runs_on(self, tick: int) -> bool:
        """Whether the block runs on scan number ``tick`` (0 = the first after reset)."""
        return tick % self.period == self.phase

    def text(self) -> str:
        lines = [f"block {self.name}:"]
        if self.rated:
            lines[0] = (f"block {self.name} period={self.period} phase={self.phase} "
                        f"run=%{self.run.id}:")
            lines += ["  " + h.text() for h in self.holds]
        lines += ["  " + s.text() for s in self.states]
        lines += ["  " + n.text() for n in self.nodes]
        return "\n".join(lines)


@dataclass(eq=False)
class Program:
    """The whole controller: blocks in scan order, program-level states, tables, I/O."""

    name: str
    target: object
    blocks: list[Block] = field(default_factory=list)
    nodes: list[Node] = field(default_factory=list)
    states: list[State] = field(default_factory=list)     # every state, program-level first
    tables: list[Table] = field(default_factory=list)
    inputs: list[Node] = field(default_factory=list)
    outputs: list[tuple[str, Node, str]] = field(default_factory=list)  # (name, node, doc)
    sites: list[Node] = field(default_factory=list)
    doc: str = ""
    gains_hash: str = ""
    #: Names of the scalings of the process image, documented (name -> text).
    scaling: dict = field(default_factory=dict)
    #: The values of rated blocks read outside them (module docstring, "Rates").
    holds: list[Hold] = field(default_factory=list)

    @property
    def storage_size(self) -> int:
        """Elements of the state storage ``S`` of the back ends: the states, then the holds."""
        return len(self.states) + len(self.holds)

    @property
    def hyperperiod(self) -> int:
        """The least common multiple of the blocks' periods (scans): the schedule repeats."""
        return math.lcm(*(b.period for b in self.blocks)) if self.blocks else 1

    def text(self) -> str:
        """Canonical text of the whole program."""
        lines = [f"program {self.name} target={getattr(self.target, 'name', self.target)}"]
        lines += [t.text() for t in self.tables]
        lines += [f"input %{n.id} {n.attrs['name']} [{n.type.text()}]" for n in self.inputs]
        lines += [s.text() for s in self.states if s.block is None]
        top = [n for n in self.nodes if n.block is None]
        lines += [n.text() for n in top if n.op is not Op.INPUT]
        for b in self.blocks:
            lines.append(b.text())
        lines += [f"output {name} = %{n.id}" for name, n, _ in self.outputs]
        return "\n".join(lines)

    @property
    def program_states(self) -> list[State]:
        return [s for s in self.states if s.block is None]
