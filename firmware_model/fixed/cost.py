"""Operation counts, execution time and memory of a program on a target (``tmv-ftc budget``).

A visitor over the IR: each node is counted as the instructions its emitted ST needs (the
codegen emits exactly one statement per node, ``codegen``), by class (``targets``):

* every literal scaling of a non-constant operand (a DINT multiplication or division by
  2**n, ``lowering.operand_scalings``) is one word instruction, counted once per POU when
  several nodes of the POU share it (``lowering.shared_scalings``); a constant is scaled
  when it is written (a literal). The node's own operation is one word instruction (add,
  multiply, divide, compare, select, limit, min/max, abs, table access, the move of an input
  or an output, the copy of a state read that is not read in place,
  ``lowering.state_reads_in_place``); a product by a constant raw 1 is its operand's
  variable (``lowering.aliases``): none;
* a saturation site adds a LIMIT, a compare and a Boolean OR (the overflow latch);
* the integer square root (``ir.isqrt_plc``) is the zero guard and the result move (2), a
  binary compare cascade (4 compares), the tangent guess (a division and an add), two
  Newton steps of 3 word instructions (a division, an add, a halving division) and the
  correction (a division, a compare, a decrement): 17 on the executed path;
* on the REAL profile arithmetic (add, sub, mul, div, sqrt) is one floating-point
  instruction, scalings vanish, and moves/compares/selects stay word instructions.

Multi-rate programs (``ir`` module docstring, "Rates"; realisation (a), phase slots in one
task): a rated block's instructions execute only on the scans of its slot, and the IF around
its call costs the top level one conditional jump per scan. The schedule repeats after the
hyperperiod H (the least common multiple of the periods); the time of scan t (0 <= t < H) is
the top level, every period-1 block and the rated blocks whose slot is t. The budget is the
**worst scan** (``ProgramCost.worst_tick``): ``total_us`` and ``share_of_period`` are that
scan's time and its share of the scan period, the figure compared with the target's
``max_share``; ``all_blocks_us`` is every block once (what the single-rate program takes).
For a single-rate program H = 1 and the two are the same.

Memory: every state, input, output and the value passed between blocks is a 4-byte DINT
(1 byte for a BOOL) of an instance DB; every table entry 4 bytes of the gain DB; the overflow
flags one BOOL each. Temporaries live in the local stack and are not counted.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from firmware_model.fixed.ir import MAX_SHIFT, Node, Op, Program
from firmware_model.fixed.lowering import (
    aliases,
    operand_scalings,
    pou_key,
    shared_scalings,
    state_reads_in_place,
)
from firmware_model.fixed.targets import Target

__all__ = ["BlockCost", "ProgramCost", "program_cost", "ISQRT_WORD_OPS"]

ISQRT_WORD_OPS = 2 + 4 + 2 + 2 * 3 + 3

_WORD_ONE = {Op.ADD, Op.SUB, Op.NEG, Op.ABS, Op.MUL, Op.DIV, Op.MIN, Op.MAX, Op.LIMIT, Op.SEL,
             Op.CMP, Op.LOOKUP, Op.B2I, Op.STATE, Op.INPUT}
_REAL_MATH = {Op.ADD, Op.SUB, Op.MUL, Op.DIV, Op.SQRT}


@dataclass
class BlockCost:
    name: str
    ops: Counter = field(default_factory=Counter)           # by IR op name
    instructions: Counter = field(default_factory=Counter)  # by class: bit/word/real
    state_bytes: int = 0
    io_bytes: int = 0
    #: the block's rate (scans): it runs on the scans t with t mod period = phase
    period: int = 1
    phase: int = 0

    def runs_on(self, tick: int) -> bool:
        return tick % self.period == self.phase

    def time_us(self, target: Target) -> float:
        return sum(n * target.us_per_instruction[c] for c, n in self.instructions.items())


@dataclass
class ProgramCost:
    target: Target
    period_ms: float
    blocks: list[BlockCost]
    const_bytes: int
    flag_bytes: int

    #: the schedule's hyperperiod (scans)
    hyperperiod: int = 1

    def tick_us(self, tick: int) -> float:
        """The time of scan ``tick`` of the hyperperiod: the blocks that run on it."""
        return sum(b.time_us(self.target) for b in self.blocks if b.runs_on(tick))

    @property
    def worst_tick(self) -> int:
        """The scan of the hyperperiod that takes longest (the first of equals)."""
        return max(range(self.hyperperiod), key=lambda t: (self.tick_us(t), -t))

    @property
    def total_us(self) -> float:
        """The worst scan's time (module docstring): what the scan period must hold."""
        return self.tick_us(self.worst_tick)

    @property
    def all_blocks_us(self) -> float:
        """Every block once: the single-rate program's time."""
        return sum(b.time_us(self.target) for b in self.blocks)

    @property
    def share(self) -> float:
        return self.total_us / (self.period_ms * 1000.0)

    @property
    def state_bytes(self) -> int:
        return sum(b.state_bytes + b.io_bytes for b in self.blocks) + self.flag_bytes

    @property
    def memory_bytes(self) -> int:
        return self.state_bytes + self.const_bytes

    @property
    def within_budget(self) -> bool:
        return (self.share <= self.target.max_share
                and self.memory_bytes <= self.target.memory_budget_bytes)

    def to_json(self) -> dict:
        t = self.target
        scan = self.period_ms * 1000.0
        slots = []
        for k in range(self.hyperperiod):
            us = self.tick_us(k)
            slots.append({"tick": k, "offset_ms": round(k * self.period_ms, 6),
                          "rated_blocks": [b.name for b in self.blocks
                                           if b.period > 1 and b.runs_on(k)],
                          "time_us": round(us, 3), "share_of_period": round(us / scan, 5)})
        w = self.worst_tick
        return {
            "target": t.name,
            "period_ms": self.period_ms,
            "clock_hz": t.clock_hz,
            "total_us": round(self.total_us, 3),
            "share_of_period": round(self.share, 5),
            "share_definition": "the worst scan of the multi-rate schedule: its time over "
                                "the scan period (docs/firmware.md, the budget definition)",
            "max_share": t.max_share,
            "meets_target": self.share <= t.max_share,
            "all_blocks_us": round(self.all_blocks_us, 3),
            "hyperperiod_scans": self.hyperperiod,
            "worst_tick": {"tick": w, "time_us": round(self.tick_us(w), 3),
                           "share_of_period": round(self.tick_us(w) / scan, 5)},
            "slots": slots,
            "state_bytes": self.state_bytes,
            "const_bytes": self.const_bytes,
            "memory_bytes": self.memory_bytes,
            "memory_budget_bytes": t.memory_budget_bytes,
            "within_budget": self.within_budget,
            "us_per_instruction": dict(t.us_per_instruction),
            "source": t.source,
            "blocks": [{"name": b.name, "ops": dict(sorted(b.ops.items())),
                        "instructions": dict(sorted(b.instructions.items())),
                        "time_us": round(b.time_us(t), 3),
                        "share_of_period": round(b.time_us(t) / scan, 5),
                        "period_scans": b.period, "period_ms": b.period * self.period_ms,
                        "phase": b.phase,
                        "state_bytes": b.state_bytes + b.io_bytes} for b in self.blocks],
        }


def _literal_ops(d: int) -> int:
    """Literal multiplications/divisions ``scale(x, d)`` needs (chunks of at most 2**30)."""
    return -(-abs(d) // MAX_SHIFT)


class _Counter:
    """Counts the nodes of one program the way ``codegen.emitter`` writes them."""

    def __init__(self, prog: Program, target: Target):
        self.target = target
        self.lint = bool(target.allow_lint) and not target.real
        self.shared = set() if target.real else shared_scalings(prog, self.lint)
        self.in_place = state_reads_in_place(prog)
        self.aliases = {} if target.real else aliases(prog)
        self.seen: set = set()

    def scalings(self, n: Node) -> int:
        words = 0
        for a, q, d, sharable in operand_scalings(n, self.lint):
            key = (pou_key(n), a.id, q)
            if sharable and key in self.shared:
                if key in self.seen:
                    continue
                self.seen.add(key)
            words += _literal_ops(d)
        return words

    def count(self, n: Node, c: BlockCost) -> None:
        op = n.op
        c.ops[op.value] += 1
        ins = c.instructions
        if op is Op.CONST or n.id in self.aliases:
            return  # an immediate operand; the operand's own variable
        if op in (Op.AND, Op.OR, Op.NOT):
            ins["bit"] += 1
            return
        if op is Op.STATE and n.id in self.in_place:
            pass  # the instance variable itself is the operand
        elif self.target.real:
            if op in _REAL_MATH:
                ins["real"] += 1
            elif op is Op.CAST:
                ins["real" if n.attrs.get("int") else "word"] += 1 if n.attrs.get("int") else 0
            else:
                ins["word"] += 1
        else:
            if op is Op.SQRT:
                ins["word"] += ISQRT_WORD_OPS
            elif op is Op.CAST:
                pass  # its scaling is counted below
            elif op in _WORD_ONE:
                ins["word"] += 1
            ins["word"] += self.scalings(n)
        if n.site is not None:
            ins["word"] += 2  # LIMIT and the compare
            ins["bit"] += 1   # the latch


def program_cost(prog: Program, target: Target, period_ms: float | None = None) -> ProgramCost:
    """Counts per block (the top-level glue, if any, as block ``"(top)"``)."""
    period = target.default_period_ms if period_ms is None else float(period_ms)
    costs = {b.name: BlockCost(b.name, period=b.period, phase=b.phase) for b in prog.blocks}
    top = BlockCost("(top)")
    counter = _Counter(prog, target)
    for n in prog.nodes:
        counter.count(n, costs[n.block.name] if n.block is not None else top)
    # moves: state commits, outputs, values passed between blocks
    passed = _passed_values(prog)
    for st in prog.states:
        owner = costs[st.block.name] if st.block is not None else top
        owner.instructions["word"] += 1
        owner.state_bytes += 1 if st.type.is_bool else 4
    for _name, n, _ in prog.outputs:
        top.instructions["word"] += 1
        top.io_bytes += 1 if n.is_bool else 4
    for n in prog.inputs:
        top.io_bytes += 1 if n.is_bool else 4
    for blk_name, nodes in passed.items():
        c = costs[blk_name]
        for n in nodes:
            c.instructions["word"] += 1
            c.io_bytes += 1 if n.is_bool else 4
    for b in prog.blocks:
        if b.rated:
            top.instructions["word"] += 1  # the IF around its call: a conditional jump
    for h in prog.holds:
        # a hold is a VAR_OUTPUT of the rated block's instance DB that must keep its value
        costs[h.node.block.name].io_bytes += 1 if h.node.is_bool else 4
    const_bytes = sum(4 * len(t.values) for t in prog.tables)
    blocks = ([top] if top.ops or top.instructions else []) + [costs[b.name]
                                                                for b in prog.blocks]
    return ProgramCost(target=target, period_ms=period, blocks=blocks, const_bytes=const_bytes,
                       flag_bytes=len(prog.sites), hyperperiod=prog.hyperperiod)


def _passed_values(prog: Program) -> dict[str, list[Node]]:
    """Per block, the values it receives from outside (its VAR_INPUTs)."""
    out: dict[str, dict[int, Node]] = {b.name: {} for b in prog.blocks}
    for n in prog.nodes:
        if n.block is None:
            continue
        for a in n.args:
            if a.block is not n.block and a.op is not Op.CONST:
                out[n.block.name][a.id] = a
    for st in prog.states:
        if st.block is not None and st.next.block is not st.block:
            out[st.block.name][st.next.id] = st.next
    return {k: list(v.values()) for k, v in out.items()}
