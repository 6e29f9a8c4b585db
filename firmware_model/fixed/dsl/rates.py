"""The multi-rate part of ``ProgramBuilder`` (``ir`` module docstring, "Rates"): the slot
counter of each period, the run flag of a rated block, the values it holds between its runs
(docs/firmware.md, "The multi-rate program")."""

from __future__ import annotations

from firmware_model.fixed.analysis import round_raw
from firmware_model.fixed.dsl.functions import limit
from firmware_model.fixed.dsl.signals import Sig, StateSig
from firmware_model.fixed.ir import Block, FixedPointError, Hold, Node, Op, Program, hold_init

__all__ = ["RatesMixin"]


class RatesMixin:
    """Methods of ``ProgramBuilder`` for rated blocks (``ProgramBuilder.block(period=,
    phase=)``); they use its ``_slots``, ``_hold_inits``, ``_block`` and ``_enable``."""

    def slot(self, period: int) -> StateSig:
        """The slot counter of ``period`` scans (``ir`` module docstring, "Rates"): a
        program-level state counting the scans since reset modulo ``period``, created once
        per period, outside every ``enabled`` section (it counts every scan)."""
        if period in self._slots:
            return self._slots[period]
        if self._block is not None:
            raise FixedPointError("slot counters are declared outside blocks")
        ms = getattr(self.target, "default_period_ms", 10.0) * period
        label = f"{ms:g}ms".replace(".", "_")
        prev = self._enable
        self._enable = None
        try:
            c = self.state(f"slot_{label}", 0.0, float(period - 1), frac=0,
                           program_level=True,
                           doc=f"scan counter modulo {period} (a {ms:g} ms frame of "
                               f"{period} slots)")
            name = c.state.name
            wrap = self._cmp("ge", c, self.const(float(period - 1), frac=0))
            inc = c + self.const(1.0, frac=0)
            sel = self._pick(Op.SEL, [inc, self.const(0.0, frac=0)], cond=wrap)
            # the counter never exceeds period - 1, which the intervals cannot see: a LIMIT,
            # not a saturation site
            nxt = limit(0.0, sel, float(period - 1))
            for sig, what in ((wrap, "wraps"), (inc, "plus_1"), (sel, "sel"), (nxt, "next")):
                sig.node.name = f"{name}_{what}"
            c.next(nxt)
        finally:
            self._enable = prev
        self._slots[period] = c
        return c

    def initial_hold(self, value: Sig, real: float) -> Sig:
        """Declare the value ``value`` (of a rated block) holds before its block first runs
        (``ir`` module docstring, "Rates"; default: the value of its range nearest zero);
        rounded to its format and limited to its range. Returns ``value``."""
        self._hold_inits[id(value.node)] = float(real)
        return value

    def ran(self, blk: Block) -> Sig:
        """TRUE on the scans where the rated block ``blk`` runs (its ``run`` node)."""
        if blk.run is None:
            raise FixedPointError(f"block {blk.name!r} runs on every scan (period 1)")
        return self._sig(blk.run)

    def _holds(self, prog: Program) -> None:
        """The values of each rated block that are read outside it (``ir.Hold``)."""
        readers: dict[int, Node] = {}
        for n in prog.nodes:
            for a in n.args:
                if a.block is not None and a.block.rated and a.block is not n.block:
                    readers[a.id] = a
        for st in prog.states:
            a = st.next
            if a.block is not None and a.block.rated and a.block is not st.block:
                readers[a.id] = a
        for _, a, _ in prog.outputs:
            if a.block is not None and a.block.rated:
                readers[a.id] = a
        prog.holds = []
        for b in prog.blocks:
            b.holds = []
        base = len(prog.states)
        for nid in sorted(readers):
            a = readers[nid]
            init = hold_init(a.type)
            if id(a) in self._hold_inits and not a.is_bool:
                raw = round_raw(self._hold_inits[id(a)], a.type.frac)
                init = max(a.type.lo, min(a.type.hi, raw))
            h = Hold(node=a, index=base + len(prog.holds), init=init)
            prog.holds.append(h)
            a.block.holds.append(h)
