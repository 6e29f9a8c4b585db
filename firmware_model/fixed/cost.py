"""Operation counts, execution time and memory of a program on a target (``tmv-ftc budget``).

A visitor over the IR: each node is counted as the instructions its emitted ST needs (the
codegen emits exactly one statement per node, ``codegen``), by class (``targets``):

* every literal scaling of an operand (a DINT multiplication or division by 2**n) is one
  word instruction; so is the node's own operation (add, multiply, divide, compare, select,
  limit, min/max, abs, table access, the move of a state, an input or an output);
* a saturation site adds a LIMIT, a compare and a Boolean OR (the overflow latch);
* the integer square root (``ir.isqrt_plc``) is a guess from a binary compare cascade
  (4 compares and one move on the executed path), five Newton steps of 4 word instructions
  (a division, an add, a halving division, a MIN) and the zero guard (2): 27;
* on the REAL profile arithmetic (add, sub, mul, div, sqrt) is one floating-point
  instruction, scalings vanish, and moves/compares/selects stay word instructions.

Memory: every state, input, output and the value passed between blocks is a 4-byte DINT
(1 byte for a BOOL) of an instance DB; every table entry 4 bytes of the gain DB; the overflow
flags one BOOL each. Temporaries live in the local stack and are not counted.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from firmware_model.fixed.ir import Node, Op, Program
from firmware_model.fixed.targets import Target

__all__ = ["BlockCost", "ProgramCost", "program_cost", "ISQRT_WORD_OPS"]

ISQRT_WORD_OPS = 5 + 5 * 4 + 2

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

    def time_us(self, target: Target) -> float:
        return sum(n * target.us_per_instruction[c] for c, n in self.instructions.items())


@dataclass
class ProgramCost:
    target: Target
    period_ms: float
    blocks: list[BlockCost]
    const_bytes: int
    flag_bytes: int

    @property
    def total_us(self) -> float:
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
        return {
            "target": t.name,
            "period_ms": self.period_ms,
            "clock_hz": t.clock_hz,
            "total_us": round(self.total_us, 3),
            "share_of_period": round(self.share, 5),
            "max_share": t.max_share,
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
                        "share_of_period": round(b.time_us(t) / (self.period_ms * 1000), 5),
                        "state_bytes": b.state_bytes + b.io_bytes} for b in self.blocks],
        }


def _scalings(n: Node) -> int:
    """Literal scalings the node's emitted statement performs on its operands."""
    op = n.op
    if n.is_bool and op is not Op.CMP:
        return 0
    if op is Op.MUL:
        sa, sb = n.attrs["pre"]
        b_const = n.args[1].op is Op.CONST
        return int(sa > 0) + int(sb > 0 and not b_const) + int(n.attrs["post"] > 0)
    if op is Op.DIV:
        return int(n.attrs["num"] != 0) + int(n.attrs["den"] > 0)
    if op is Op.SQRT:
        return int(n.attrs["pre"] != 0)
    if op is Op.CMP:
        q = n.attrs["q"]
        return sum(1 for a in n.args if a.type.frac != q)
    if op in (Op.ADD, Op.SUB, Op.MIN, Op.MAX, Op.NEG, Op.ABS, Op.LIMIT, Op.CAST):
        return sum(1 for a in n.args if a.type.frac != n.type.frac)
    if op is Op.SEL:
        return sum(1 for a in n.args[1:] if a.type.frac != n.type.frac)
    return 0


def _count(n: Node, target: Target, c: BlockCost) -> None:
    op = n.op
    c.ops[op.value] += 1
    ins = c.instructions
    if op is Op.CONST:
        return  # an immediate operand
    if op in (Op.AND, Op.OR, Op.NOT):
        ins["bit"] += 1
        return
    if target.real:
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
        ins["word"] += _scalings(n)
    if n.site is not None:
        ins["word"] += 2  # LIMIT and the compare
        ins["bit"] += 1   # the latch


def program_cost(prog: Program, target: Target, period_ms: float | None = None) -> ProgramCost:
    """Counts per block (the top-level glue, if any, as block ``"(top)"``)."""
    period = target.default_period_ms if period_ms is None else float(period_ms)
    costs = {b.name: BlockCost(b.name) for b in prog.blocks}
    top = BlockCost("(top)")
    for n in prog.nodes:
        c = costs[n.block.name] if n.block is not None else top
        _count(n, target, c)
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
    const_bytes = sum(4 * len(t.values) for t in prog.tables)
    blocks = ([top] if top.ops or top.instructions else []) + [costs[b.name]
                                                                for b in prog.blocks]
    return ProgramCost(target=target, period_ms=period, blocks=blocks, const_bytes=const_bytes,
                       flag_bytes=len(prog.sites))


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
