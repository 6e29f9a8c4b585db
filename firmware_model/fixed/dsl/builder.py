"""``ProgramBuilder``: builds one ``ir.Program`` by running the DSL program (``dsl`` module
docstring), choosing every node's format by the rules of ``firmware_model.fixed.analysis``."""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path

from firmware_model.fixed import analysis
from firmware_model.fixed.analysis import lsb, round_raw, scaled_interval, trunc_error
from firmware_model.fixed.dsl.functions import limit
from firmware_model.fixed.dsl.rates import RatesMixin
from firmware_model.fixed.dsl.signals import Sig, StateSig, TableRef
from firmware_model.fixed.ir import (
    BOOL,
    DINT_MAX,
    MAX_FRAC,
    MAX_SHIFT,
    MIN_FRAC,
    Block,
    FixedPointError,
    Node,
    Op,
    Program,
    QType,
    RangeError,
    State,
    Table,
    TableFormatError,
    frac_for,
    scale,
    trunc_div,
)

__all__ = ["ProgramBuilder", "SPLIT_MIN_SHIFT", "RATIO_MIN_BITS", "RATIO_MAX_DEN",
           "MAX_CONST_FRAC", "ORIGIN_DEPTH"]


#: A product with a constant is split when the plain one would drop this many signal bits.
SPLIT_MIN_SHIFT = 8

#: A constant product becomes ``(a * N) / D`` (``ProgramBuilder._ratio_mul``) when the
#: constant is N / D * 2**p exactly with this many significant bits kept or more.
RATIO_MIN_BITS = 20
#: The largest denominator ``_ratio_of`` tries.
RATIO_MAX_DEN = 1 << 12


def _ratio_of(c: float) -> tuple[int, int, int] | None:
    """(N, D, p) with c == N / D * 2**p to the last bit of the double (N signed and odd or
    D odd, D > 0), when min(31 - bits(N), 31 - log2(D)) >= RATIO_MIN_BITS; else None."""
    if c == 0.0 or not math.isfinite(c):
        return None
    f = Fraction(c).limit_denominator(RATIO_MAX_DEN)
    if f == 0 or abs(float(f) - c) > abs(c) * 2.0**-52:
        return None
    N, D, p = f.numerator, f.denominator, 0
    while N % 2 == 0:
        N //= 2
        p += 1
    while D % 2 == 0:
        D //= 2
        p -= 1
    if D == 1 and abs(N) == 1:
        return None  # a power of two: the plain product loses nothing
    if min(31 - abs(N).bit_length(), 31 - math.log2(D)) < RATIO_MIN_BITS:
        return None
    return N, D, p


#: Constants keep up to this many fraction bits (they are re-quantised where they are used).
MAX_CONST_FRAC = 60



def _attr_key(attrs) -> tuple:
    out = []
    for k in sorted(attrs or {}):
        v = attrs[k]
        if isinstance(v, (State, Table)):
            v = ("obj", id(v))
        elif isinstance(v, float):
            v = repr(v)
        out.append((k, v))
    return tuple(out)


#: Files whose frames are the DSL itself, not the program being written (``_origin``).
_DSL_FILES = frozenset({str(p) for p in Path(__file__).parent.glob("*.py")}
                       | {sys.modules[Node.__module__].__file__, contextlib.__file__,
                          analysis.__file__})
#: User-code frames kept per node (``Node.origin``; ``naming`` walks them outward).
ORIGIN_DEPTH = 4


def _origin() -> tuple:
    """The frames of the program's own code that are creating a node, innermost first."""
    out = []
    f = sys._getframe(2)
    while f is not None and len(out) < ORIGIN_DEPTH:
        fn = f.f_code.co_filename
        if fn not in _DSL_FILES:
            out.append((fn, f.f_lineno))
        f = f.f_back
    return tuple(out)


class ProgramBuilder(RatesMixin):
    """Builds one :class:`ir.Program` (see the module docstring); the multi-rate part
    (slot counters, run flags, holds) is ``dsl.rates.RatesMixin``."""

    def __init__(self, name: str, target, doc: str = ""):
        self.prog = Program(name=name, target=target, doc=doc)
        self.target = target
        self._block: Block | None = None
        self._closed_blocks: set[str] = set()
        self._names: set[str] = set()
        self._const_cache: dict[tuple[int, int], Node] = {}
        self._enable: Sig | None = None
        self._cse: dict[tuple, Node] = {}
        #: Form products of two signals with a split multiply (``_split_mul``) on 32-bit
        #: targets.
        self.split_products = False
        #: Products of a signal with a constant: split the signal when the plain product
        #: would drop ``SPLIT_MIN_SHIFT`` or more of its bits.
        self.split_const_products = False
        self._splitting = False
        #: period -> the slot counter of that period (``slot``)
        self._slots: dict[int, StateSig] = {}
        #: id(node) -> the real value its hold starts at (``initial_hold``)
        self._hold_inits: dict[int, float] = {}

    # -- structure ---------------------------------------------------------------------
    @contextlib.contextmanager
    def enabled(self, enable: Sig):
        """States whose next value is set inside keep their value while ``enable`` is FALSE
        (a block that only runs on some scans, as an IF around its body would)."""
        prev = self._enable
        self._enable = enable if prev is None else (prev & enable)
        try:
            yield
        finally:
            self._enable = prev

    @contextlib.contextmanager
    def plain_products(self):
        """Products with constants made inside are plain (no ratio form, no split), where
        the caller knows the bits they drop do not matter (``mathlib.horner``)."""
        prev = self.split_const_products
        self.split_const_products = False
        try:
            yield
        finally:
            self.split_const_products = prev

    @contextlib.contextmanager
    def block(self, name: str, doc: str = "", source: str = "", equations: str = "",
              period: int = 1, phase: int = 0):
        """Nodes created inside belong to the block ``name`` (one FUNCTION_BLOCK). A
        ``period`` > 1 (scans) and a ``phase`` in [0, period) make it a rated block, run on
        the scans where the slot counter of ``period`` equals ``phase`` (``ir`` module
        docstring, "Rates")."""
        if self._block is not None:
            raise FixedPointError(f"block {name!r} opened inside block {self._block.name!r}")
        if name in self._closed_blocks:
            raise FixedPointError(f"block {name!r} is already closed; a block is written once")
        if not (isinstance(period, int) and period >= 1):
            raise FixedPointError(f"block {name!r}: period must be an integer >= 1 (scans), "
                                  f"got {period!r}")
        if not (isinstance(phase, int) and 0 <= phase < period):
            raise FixedPointError(f"block {name!r}: phase must be an integer in "
                                  f"[0, {period - 1}], got {phase!r}")
        blk = Block(name=name, doc=doc, source=source, equations=equations, period=period,
                    phase=phase)
        blk.enable = None
        if period > 1:
            c = self.slot(period)
            run = self._cmp("eq", c, self.const(float(phase), frac=0))
            run.node.name = f"{c.state.name}_is_{phase}"
            if self._enable is not None:
                # inside an enabled section the block runs in its slot only while the
                # enable is TRUE (its states then need no SEL of their own: StateSig.next)
                run = run & self._enable
                run.node.name = f"run_{name}"
                blk.enable = self._enable
            blk.run = run.node
        self.prog.blocks.append(blk)
        self._block = blk
        try:
            yield blk
        finally:
            self._block = None
            self._closed_blocks.add(name)

    def _block_index(self, blk: Block) -> int:
        return self.prog.blocks.index(blk)

    def _new(self, op: Op, args, qtype, attrs=None, interval=None, err=0.0, site=False,
             block=True) -> Node:
        if not isinstance(qtype, type(BOOL)) and not qtype.is_bool:
            lo, hi = interval if interval is not None else (qtype.lo, qtype.hi)
            if lo < -DINT_MAX or hi > DINT_MAX:
                raise RangeError(f"{op.value}: intermediate [{lo}, {hi}] exceeds 32 bits")
        blk = self._block if block else None
        key = None
        if op not in (Op.INPUT, Op.STATE, Op.CONST):
            # common subexpressions: the same operation on the same operands in the same block
            # is the same value (integer semantics are deterministic); reuse the node
            key = (op, tuple(a.id for a in args), qtype.text(), _attr_key(attrs), bool(site),
                   id(blk))
            hit = self._cse.get(key)
            if hit is not None:
                return hit
        n = Node(id=len(self.prog.nodes), op=op, args=tuple(args), type=qtype,
                 block=blk, attrs=dict(attrs or {}),
                 interval=interval if interval is not None else (qtype.lo, qtype.hi),
                 # an error bound the propagation could not form (0 * inf, inf - inf) is no
                 # bound at all: inf, never NaN (which max() and comparisons would ignore)
                 err=float(err) if float(err) >= 0.0 else math.inf, origin=_origin())
        if key is not None:
            self._cse[key] = n
        if site:
            n.site = len(self.prog.sites)
            self.prog.sites.append(n)
        self.prog.nodes.append(n)
        if n.block is not None:
            n.block.nodes.append(n)
        return n

    def _sig(self, node: Node) -> Sig:
        return Sig(node, self)

    def _unique(self, name: str) -> str:
        if name in self._names:
            raise FixedPointError(f"name {name!r} used twice")
        self._names.add(name)
        return name

    # -- leaves --------------------------------------------------------------------------
    def input(self, name: str, lo: float, hi: float, frac: int = 0, unit: str = "",
              doc: str = "") -> Sig:
        """A process-image input (DINT) whose real value is raw * 2**-frac, declared in
        [lo, hi]; the input stage saturates to the range and flags (a saturation site)."""
        if self._block is not None:
            raise FixedPointError("inputs are declared outside blocks")
        t = QType.from_real(lo, hi, frac)
        n = self._new(Op.INPUT, (), t, {"name": self._unique(name), "unit": unit, "doc": doc},
                      interval=(-DINT_MAX, DINT_MAX), site=True, block=False)
        self.prog.inputs.append(n)
        return self._sig(n)

    def bool_input(self, name: str, doc: str = "") -> Sig:
        if self._block is not None:
            raise FixedPointError("inputs are declared outside blocks")
        n = self._new(Op.INPUT, (), BOOL, {"name": self._unique(name), "unit": "", "doc": doc},
                      block=False)
        self.prog.inputs.append(n)
        return self._sig(n)

    def output(self, name: str, value: Sig, doc: str = "") -> None:
        self._unique(name)
        self.prog.outputs.append((name, value.node, doc))

    def const(self, value: float, frac: int | None = None) -> Sig:
        """A constant, quantised once (rounded to nearest) at ``frac`` (default: the most
        fraction bits that fit, at most 30 beyond the value's own bits)."""
        if not math.isfinite(value):
            raise RangeError(f"constant {value!r} is not finite")
        if frac is None:
            frac = frac_for(abs(value), cap=MAX_CONST_FRAC) if value != 0.0 else 0
        raw = round_raw(value, frac)
        if abs(raw) > DINT_MAX:
            raise RangeError(f"constant {value!r} does not fit a DINT at frac {frac}")
        key = (raw, frac, id(self._block))
        if key in self._const_cache:
            return self._sig(self._const_cache[key])
        n = self._new(Op.CONST, (), QType(frac, raw, raw),
                      {"value": raw, "error": abs(raw * 2.0**-frac - value), "real": value},
                      err=abs(raw * 2.0**-frac - value))
        self._const_cache[key] = n
        return self._sig(n)

    def state(self, name: str, lo: float = 0.0, hi: float = 0.0, init: float | bool = 0.0,
              frac: int | None = None, doc: str = "", boolean: bool = False,
              program_level: bool = False) -> StateSig:
        """A state with declared range [lo, hi] (1 bit of headroom is added to the format
        when ``frac`` is not given). ``program_level``: a delay across blocks, owned by the
        top-level block; otherwise owned by the current block and used only inside it."""
        owner = None if program_level else self._block
        if not program_level and owner is None:
            raise FixedPointError(f"state {name!r}: declare it inside a block or with "
                                  f"program_level=True")
        if boolean:
            t = BOOL
            init_raw = int(bool(init))
        else:
            if frac is None:
                frac = frac_for(2.0 * max(abs(lo), abs(hi)))
            t = QType.from_real(lo, hi, frac)
            init_raw = round_raw(float(init), frac)
            if not (t.lo <= init_raw <= t.hi):
                raise RangeError(f"state {name!r}: init {init!r} outside [{lo!r}, {hi!r}]")
        st = State(name=self._unique(name), type=t, init=init_raw, block=owner, doc=doc)
        st._index = len(self.prog.states)
        self.prog.states.append(st)
        if owner is not None:
            owner.states.append(st)
        err = 0.0 if t.is_bool else 0.5 * lsb(t.frac)
        n = self._new(Op.STATE, (), t, {"state": st}, err=err, block=not program_level)
        st.read = n
        return StateSig(n, self, st)

    def table(self, name: str, values: Sequence[float], frac: int | None = None,
              lo: float | None = None, hi: float | None = None, doc: str = "",
              source: str = "", shape: tuple[int, ...] | None = None) -> TableRef:
        """A constant table of reals quantised at ``frac`` (default: from their magnitude or
        the declared range [lo, hi]). A value outside the declared range, or that does not
        fit the Q format, is refused with a message naming the table and the value."""
        vals = [float(v) for v in values]
        if not vals:
            raise TableFormatError(f"table {name!r} is empty")
        for k, v in enumerate(vals):
            if not math.isfinite(v):
                raise TableFormatError(f"table {name!r}: entry {k} is {v!r}")
        mag = max(abs(v) for v in vals)
        if lo is None:
            lo, hi = -mag, mag
        for k, v in enumerate(vals):
            if not (lo <= v <= hi):
                raise TableFormatError(f"table {name!r}: entry {k} = {v!r} is outside its "
                                       f"declared range [{lo!r}, {hi!r}]")
        if frac is None:
            frac = frac_for(max(abs(lo), abs(hi)), cap=30)
        raws = []
        for k, v in enumerate(vals):
            r = round_raw(v, frac)
            if abs(r) > DINT_MAX:
                raise TableFormatError(f"table {name!r}: entry {k} = {v!r} does not fit Q{frac}"
                                       f" (|raw| {abs(r)} > {DINT_MAX})")
            raws.append(r)
        err = max(abs(r * 2.0**-frac - v) for r, v in zip(raws, vals))
        t = QType(frac, min(raws), max(raws))
        tab = Table(name=self._unique(name), type=t, values=tuple(raws), error=err, doc=doc,
                    source=source, real=tuple(vals))
        self.prog.tables.append(tab)
        return TableRef(tab, self, shape or (len(vals),))

    # -- typing helpers -------------------------------------------------------------------
    def _fit(self, mag_real: float, natural: int) -> int:
        return min(natural, frac_for(mag_real))

    def _check_shift(self, d: int, what: str) -> None:
        limit = 62 if getattr(self.target, "allow_lint", False) else MAX_SHIFT
        if abs(d) > limit:
            raise RangeError(f"{what}: a scaling by 2**{d} is beyond the {limit}-bit literal "
                             f"range; give the operands closer formats")

    def _finish_numeric(self, op, args, q, interval, err, attrs=None) -> Sig:
        lo, hi = interval
        return self._sig(self._new(op, args, QType(q, lo, hi), attrs, interval=interval,
                                   err=err))

    # -- operations ------------------------------------------------------------------------
    def _numeric(self, *sigs: Sig) -> None:
        for s in sigs:
            if s.node.is_bool:
                raise FixedPointError(f"numeric operation on a BOOL: {s.node.text()}")

    def _addsub(self, op: Op, a: Sig, b: Sig) -> Sig:
        self._numeric(a, b)
        na, nb = a.node, b.node
        ra, rb = a.real_range, b.real_range
        if op is Op.ADD:
            rlo, rhi = ra[0] + rb[0], ra[1] + rb[1]
        else:
            rlo, rhi = ra[0] - rb[1], ra[1] - rb[0]
        nat = max(n.type.frac for n in (na, nb) if n.op is not Op.CONST) \
            if (na.op is not Op.CONST or nb.op is not Op.CONST) else max(na.type.frac,
                                                                         nb.type.frac)
        q = self._fit(max(abs(rlo), abs(rhi)), nat)
        while True:
            na, nb = self._requant(a.node, q), self._requant(b.node, q)
            self._check_shift(q - na.type.frac, "add")
            self._check_shift(q - nb.type.frac, "add")
            alo, ahi = scaled_interval(na, q)
            blo, bhi = scaled_interval(nb, q)
            lo, hi = (alo + blo, ahi + bhi) if op is Op.ADD else (alo - bhi, ahi - blo)
            if max(-lo, hi) <= DINT_MAX:
                break
            q -= 1
        err = na.err + nb.err + trunc_error(na, q) + trunc_error(nb, q)
        return self._finish_numeric(op, (na, nb), q, (lo, hi), err)

    def _unary(self, op: Op, a: Sig) -> Sig:
        self._numeric(a)
        n = a.node
        lo, hi = n.type.lo, n.type.hi
        if op is Op.NEG:
            lo, hi = -hi, -lo
        elif op is Op.ABS:
            lo, hi = (lo, hi) if lo >= 0 else ((-hi, -lo) if hi <= 0 else (0, max(-lo, hi)))
        return self._finish_numeric(op, (n,), n.type.frac, (lo, hi), n.err)

    def _mul(self, a: Sig, b: Sig) -> Sig:
        self._numeric(a, b)
        # put a constant second
        if a.node.op is Op.CONST and b.node.op is not Op.CONST:
            a, b = b, a
        if (self.split_products and not self._splitting and a.node.op is not Op.CONST
                and b.node.op is not Op.CONST and a.node is not b.node
                and not getattr(self.target, "allow_lint", False)
                and not getattr(self.target, "real", False)):
            return self._split_mul(a, b)
        plain = self._plain_mul(a, b)
        if (self.split_const_products and not self._splitting and b.node.op is Op.CONST
                and a.node.op is not Op.CONST and plain.node.op is Op.MUL
                and plain.node.attrs["pre"][0] >= SPLIT_MIN_SHIFT
                and not getattr(self.target, "allow_lint", False)
                and not getattr(self.target, "real", False)):
            # the plain product drops many bits of the signal: a ratio of small integers
            # if the constant is one, else split it (the plain node is left unused and
            # removed by finish())
            ratio = self._ratio_mul(a, b)
            if ratio is not None:
                return ratio
            return self._split_mul(a, b, force=True)
        return plain

    def _ratio_mul(self, a: Sig, b: Sig) -> Sig | None:
        """a * c for a constant c = N / D * 2**p exactly (small integers N, D > 0, found by
        ``_ratio_of``) as ``(a * N) / D``: a MUL by the integer N (pre-shifting a by about
        the bits of N) and a DIV by the constant D whose numerator is first scaled up to the
        full DINT width; 2**p is free (the quotient's format). Two to four word instructions
        against about ten for the split multiply; it keeps min(31 - bits(N), 31 - log2(D))
        significant bits (``RATIO_MIN_BITS`` or more), where the plain product keeps about
        15. None when c is not such a ratio."""
        nb = b.node
        c = float(nb.attrs["real"])
        r = _ratio_of(c)
        if r is None:
            return None
        N, D, p = r
        t = a if N == 1 else self._plain_mul(a, self.const(float(N), 0))
        nt = t.node
        qt = nt.type.frac
        amag = max(nt.type.mag, 1)
        m = min(MAX_SHIFT, int(math.floor(math.log2(DINT_MAX / amag))))
        while m > -MAX_SHIFT and qt + m - p > MAX_FRAC:
            m -= 1
        q = qt + m - p
        if not (MIN_FRAC <= q <= MAX_FRAC):
            return None
        nd = self.const(D * 2.0**-p, p).node   # raw D exactly
        if nd.type.lo != D:
            return None
        self._check_shift(m, "div")
        lo, hi = (trunc_div(scale(nt.type.lo, m), D), trunc_div(scale(nt.type.hi, m), D))
        err = nt.err * (2.0**p / D) + lsb(q)
        return self._finish_numeric(Op.DIV, (nt, nd), q, (lo, hi), err, {"num": m, "den": 0})

    def _split_mul(self, a: Sig, b: Sig, force: bool = False) -> Sig:
        """a * b as a_hi * b + a_lo * b (a split multiply in 32-bit operations): a_hi is a
        truncated to 8 significant bits of its range and a_lo = a - a_hi the small rest, so
        each partial product keeps about 23 bits of b (a plain 32-bit product keeps ~15 of
        each operand). Used for products of two signals when ``split_products`` is set; a
        product whose plain pre-shifts lose little is formed plainly."""
        na, nb = a.node, b.node
        if nb.op is not Op.CONST and na.type.mag.bit_length() < nb.type.mag.bit_length():
            a, b, na, nb = b, a, nb, na
        bits_a = na.type.mag.bit_length()
        S = na.type.frac + nb.type.frac - self._fit(
            na.type.mag * 2.0**-na.type.frac * nb.type.mag * 2.0**-nb.type.frac,
            na.type.frac + nb.type.frac)
        if not force and (S <= 8 or bits_a <= 12):
            return self._plain_mul(a, b)
        k = na.type.frac - (bits_a - 8)          # a_hi: multiples of 2**-k, 8 bits
        self._splitting = True
        try:
            lo, hi = a.real_range
            a_hi = self._cast(a, lo, hi, k, declared=False)
            step = 2.0**-k
            # |a - trunc(a)| < step with the sign of a: the limit never acts, it only tells
            # the analysis what it cannot see
            a_lo = limit(-step if lo < 0 else 0.0, a - a_hi, step if hi > 0 else 0.0)
            return a_hi * b + a_lo * b
        finally:
            self._splitting = False

    def _plain_mul(self, a: Sig, b: Sig) -> Sig:
        na, nb = a.node, b.node
        qa, qb = na.type.frac, nb.type.frac
        ma, mb = na.type.mag * 2.0**-qa, nb.type.mag * 2.0**-qb
        q = self._fit(ma * mb, qa + qb)
        lint = getattr(self.target, "allow_lint", False)
        b_const = nb.op is Op.CONST
        while True:
            S = qa + qb - q
            if lint:
                sa, sb, post = 0, 0, S
                nb2 = nb
            else:
                bits_a = max(na.type.mag.bit_length(), 1)
                bits_b = max(nb.type.mag.bit_length(), 1)
                free = 0
                if b_const and nb.type.lo:
                    # a constant's trailing zero bits are dropped without loss first
                    raw = abs(nb.type.lo)
                    free = min(S, (raw & -raw).bit_length() - 1)
                rest = S - free
                sa = max(0, min(rest, round((rest + bits_a - (bits_b - free)) / 2)))
                sb = S - sa
                post = 0
                nb2 = nb
                if b_const and sb:
                    real = nb.attrs["real"]
                    nb2 = self.const(real, qb - sb).node
                    sb = 0
            alo, ahi = scale(na.type.lo, -sa), scale(na.type.hi, -sa)
            blo, bhi = scale(nb2.type.lo, -sb), scale(nb2.type.hi, -sb)
            prods = (alo * blo, alo * bhi, ahi * blo, ahi * bhi)
            plo, phi = min(prods), max(prods)
            if na is nb and alo < 0 < ahi:
                plo = 0  # a square: both truncated operands have the sign of a
            lim = (2**63 - 1) if lint else DINT_MAX
            if max(-plo, phi) <= lim:
                lo, hi = scale(plo, -post), scale(phi, -post)
                if max(-lo, hi) <= DINT_MAX:
                    break
            q -= 1
        self._check_shift(-sa, "mul")
        self._check_shift(-sb, "mul")
        self._check_shift(-post, "mul")
        # error: operand errors through the product, plus the truncations
        da = na.err + (lsb(qa - sa) if sa else 0.0)
        db = nb2.err + (lsb(nb2.type.frac - sb) if sb else 0.0)
        err = mb * da + ma * db + da * db + (lsb(q) if post else 0.0)
        attrs = {"pre": (sa, sb), "post": post}
        return self._finish_numeric(Op.MUL, (na, nb2), q, (lo, hi), err, attrs)

    def _div(self, a: Sig, b: Sig, out: tuple[float, float] | None = None) -> Sig:
        self._numeric(a, b)
        na, nb = a.node, b.node
        if nb.type.lo <= 0 <= nb.type.hi:
            raise RangeError(f"division by a signal whose range [{b.real_range[0]:.6g}, "
                             f"{b.real_range[1]:.6g}] contains zero ({nb.text()}); guard it "
                             f"with maximum()/limit() first")
        qa, qb = na.type.frac, nb.type.frac
        ma = na.type.mag * 2.0**-qa
        bmin = min(abs(nb.type.lo), abs(nb.type.hi)) * 2.0**-qb
        mq = ma / bmin if out is None else max(abs(out[0]), abs(out[1]))
        lint = getattr(self.target, "allow_lint", False)
        # about 15 bits for the quotient on 32-bit targets (the divisor keeps the rest)
        q = frac_for(mq) - (0 if lint else 15)
        q = min(q, 40)
        amag = max(na.type.mag, 1)
        nlimit = (2**62) if lint else DINT_MAX
        while True:
            D = q - qa + qb
            m_max = int(math.floor(math.log2(nlimit / amag)))
            if D <= m_max:
                m, k = D, 0
            else:
                m, k = m_max, D - m_max
            blo, bhi = scale(nb.type.lo, -k), scale(nb.type.hi, -k)
            if min(abs(blo), abs(bhi)) >= 1 and (blo > 0 or bhi < 0):
                alo, ahi = scale(na.type.lo, m), scale(na.type.hi, m)
                qs = [trunc_div(x, y) for x in (alo, ahi) for y in (blo, bhi)]
                lo, hi = min(qs), max(qs)
                if max(-lo, hi) <= DINT_MAX:
                    break
            q -= 1
        self._check_shift(m, "div")
        self._check_shift(-k, "div")
        da = na.err + (lsb(qa + m) if m < 0 else 0.0)
        db = nb.err + (lsb(qb - k) if k else 0.0)
        den = bmin - db
        err = math.inf if den <= 0 else (da + mq * db) / den + lsb(q)
        attrs = {"num": m, "den": k}
        if out is not None:
            t = QType.from_real(out[0], out[1], q)
            if lo < t.lo or hi > t.hi:
                return self._sig(self._new(Op.DIV, (na, nb), t, attrs, interval=(lo, hi),
                                           err=err, site=True))
        return self._finish_numeric(Op.DIV, (na, nb), q, (lo, hi), err, attrs)

    def _sqrt(self, a: Sig) -> Sig:
        self._numeric(a)
        n = a.node
        if n.type.lo < 0:
            raise RangeError(f"square root of a signal whose range reaches "
                             f"{a.real_range[0]:.6g} < 0 ({n.text()}); use maximum(x, 0)")
        qa = n.type.frac
        mag = max(n.type.mag, 1)
        m_max = int(math.floor(math.log2(DINT_MAX / mag)))
        q = min((qa + m_max) // 2, frac_for(math.sqrt(a.real_range[1]) or 1.0))
        pre = 2 * q - qa
        self._check_shift(pre, "sqrt")
        lo, hi = math.isqrt(scale(n.type.lo, pre)), math.isqrt(scale(n.type.hi, pre))
        d = n.err + (lsb(qa + pre) if pre < 0 else 0.0)
        rlo = a.real_range[0]
        e = math.sqrt(d) if rlo <= 0 else min(math.sqrt(d), d / (2.0 * math.sqrt(rlo)))
        return self._finish_numeric(Op.SQRT, (n,), q, (lo, hi), e + lsb(q), {"pre": pre})

    def _requant(self, n: Node, q: int) -> Node:
        """A constant operand re-quantised at frac q (free: the literal changes), if it fits;
        any other node as it is."""
        if n.op is not Op.CONST or n.type.frac == q:
            return n
        raw = round_raw(n.attrs["real"], q)
        if abs(raw) > DINT_MAX:
            return n
        return self.const(n.attrs["real"], q).node

    def _common_q(self, nodes: Sequence[Node]) -> int:
        """The frac for an op that merely picks one of its operands (MIN, MAX, SEL, CMP):
        the largest frac of its non-constant operands that keeps every operand in range."""
        var = [n for n in nodes if n.op is not Op.CONST] or list(nodes)
        q = max(n.type.frac for n in var)
        while any(max(abs(x) for x in scaled_interval(self._requant(n, q), q)) > DINT_MAX
                  for n in nodes):
            q -= 1
        return q

    def _pick(self, op: Op, args: Sequence[Sig], attrs=None, cond: Sig | None = None) -> Sig:
        self._numeric(*args)
        q = self._common_q([s.node for s in args])
        nodes = [self._requant(s.node, q) for s in args]
        ivs = [scaled_interval(n, q) for n in nodes]
        if op is Op.MIN:
            lo, hi = min(i[0] for i in ivs), min(i[1] for i in ivs)
        elif op is Op.MAX:
            lo, hi = max(i[0] for i in ivs), max(i[1] for i in ivs)
        else:  # SEL
            lo, hi = min(i[0] for i in ivs), max(i[1] for i in ivs)
        err = max(n.err + trunc_error(n, q) for n in nodes)
        allargs = ((cond.node,) if cond is not None else ()) + tuple(nodes)
        return self._finish_numeric(op, allargs, q, (lo, hi), err, attrs)

    def _cmp(self, rel: str, a: Sig, b: Sig) -> Sig:
        self._numeric(a, b)
        q = self._common_q([a.node, b.node])
        na, nb = self._requant(a.node, q), self._requant(b.node, q)
        return self._sig(self._new(Op.CMP, (na, nb), BOOL, {"rel": rel, "q": q}))

    def _bool(self, op: Op, a: Sig, b=None) -> Sig:
        args = (a,) if b is None else (a, b)
        for s in args:
            if not isinstance(s, Sig) or not s.node.is_bool:
                raise FixedPointError(f"{op.value}: BOOL operands expected, got {s!r}")
        return self._sig(self._new(op, tuple(s.node for s in args), BOOL))

    def _cast(self, a: Sig, lo: float, hi: float, frac: int | None = None,
              declared: bool = True, what: str = "clamp") -> Sig:
        self._numeric(a)
        n = a.node
        if frac is None:
            frac = min(frac_for(max(abs(lo), abs(hi))), max(n.type.frac, 0) + 30)
        t = QType.from_real(lo, hi, frac)
        self._check_shift(frac - n.type.frac, what)
        d = frac - n.type.frac
        err = n.err + trunc_error(n, frac)
        attrs = {}
        if d > 0:
            # scaling up: saturate in the operand's format first (the bounds that scale to
            # inside [t.lo, t.hi]), so that the scaled value cannot overflow 32 bits
            blo, bhi = -((-t.lo) >> d), t.hi >> d        # ceil(lo / 2**d), floor(hi / 2**d)
            site = declared and (n.type.lo < blo or n.type.hi > bhi)
            if site:
                attrs["pre_limit"] = (blo, bhi)
                ilo, ihi = max(n.type.lo, blo) << d, min(n.type.hi, bhi) << d
                interval = (n.type.lo, n.type.hi)
            else:
                ilo, ihi = scaled_interval(n, frac)
                interval = (ilo, ihi)
        else:
            ilo, ihi = scaled_interval(n, frac)
            interval = (ilo, ihi)
            site = declared and (ilo < t.lo or ihi > t.hi)
        if not declared or not site:
            t = QType(frac, ilo, ihi) if not site else t
        if not site and frac == n.type.frac and (t.lo, t.hi) == (n.type.lo, n.type.hi):
            return a
        if site and d > 0:
            t = QType(frac, ilo, ihi)
        return self._sig(self._new(Op.CAST, (n,), t, attrs, interval=interval, err=err,
                                   site=site))

    def _lookup(self, table: Table, index: Sig) -> Sig:
        n = index.node
        if n.is_bool or n.type.frac != 0:
            raise FixedPointError(f"table {table.name!r}: the index must be an integer "
                                  f"(frac 0), got {n.text()}")
        if n.type.lo < 0 or n.type.hi >= len(table.values):
            raise RangeError(f"table {table.name!r}: index range [{n.type.lo}, {n.type.hi}] "
                             f"is not inside [0, {len(table.values) - 1}]")
        sub = table.values[n.type.lo:n.type.hi + 1]
        t = QType(table.type.frac, min(sub), max(sub))
        return self._sig(self._new(Op.LOOKUP, (n,), t, {"table": table}, err=table.error))

    # -- finish ---------------------------------------------------------------------------
    def finish(self) -> Program:
        """Check the program and remove what no output and no state update needs (dead
        nodes and unused tables); node ids and saturation-site numbers are renumbered in
        dataflow order."""
        prog = self.prog
        for st in prog.states:
            if st.next is None:
                raise FixedPointError(f"state {st.name!r} has no next value")
        if not prog.outputs:
            raise FixedPointError("a program needs outputs")
        live: set[int] = set()
        stack = [n for _, n, _ in prog.outputs] + [st.next for st in prog.states]
        stack += [st.read for st in prog.states] + list(prog.inputs)
        stack += [b.run for b in prog.blocks if b.run is not None]
        while stack:
            n = stack.pop()
            if n.id in live:
                continue
            live.add(n.id)
            stack.extend(n.args)
        keep = [n for n in prog.nodes if n.id in live]
        for k, n in enumerate(keep):
            n.id = k
        prog.nodes = keep
        for b in prog.blocks:
            b.nodes = [n for n in b.nodes if n.id < len(keep) and keep[n.id] is n]
        prog.sites = [n for n in keep if n.site is not None]
        for k, n in enumerate(prog.sites):
            n.site = k
        used = {id(n.attrs["table"]) for n in keep if n.op is Op.LOOKUP}
        prog.tables = [t for t in prog.tables if id(t) in used]
        self._holds(prog)
        return prog


# -- functions ------------------------------------------------------------------------------
