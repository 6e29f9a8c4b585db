"""How the Structured Text lowers the IR: the operand scalings each node performs, which of
them a POU computes once and shares, and which state reads need no copy.

The ST emitter (``codegen.emitter``) and the cost model (``cost``) both read this module, so
the instruction counts of ``tmv-ftc budget`` are those of the emitted text. Nothing here
changes a value: a shared scaling is the same ``ir.scale`` of the same operand, and a state
read in place reads the value the copy would have held. The Python, C and numpy back ends
compute the same integers without this module (the Python executor shares a repeated
scaling its own way, over its one step function).

* **Operand scalings** (``operand_scalings``): the operands a node brings to another Q format
  (``ir.scale``) before its operation: MUL's pre-scalings, DIV's numerator and divisor, the
  alignment of ADD/SUB/MIN/MAX/LIMIT/SEL/ABS/NEG/CAST operands to the result's format, CMP's
  common format, SQRT's pre-scaling. A constant operand is scaled when it is emitted (a
  literal, no instruction); a Boolean is never scaled.
* **Shared scalings** (``shared_scalings``): a (POU, operand, format) that two or more nodes
  of the same POU (one block, or the top level) ask for is computed once into a temporary at
  its first use. One word instruction either way for the first use; the others cost none.
* **Aliases** (``aliases``): a product with a constant whose raw value is 1 and no operand
  scaling has the raw value of its other operand (only the format's label differs), so the
  ST uses that operand's variable and writes no statement.
* **State reads in place** (``state_reads_in_place``): a state's value at the start of the
  scan is its instance variable until the commit at the end of the POU, so the ST reads the
  variable itself instead of copying it to a temporary, unless the read is the next value of
  a state (a commit of another state could then have overwritten it), is passed out of its
  block, or is a saturation site.
"""

from __future__ import annotations

from collections import Counter

from firmware_model.fixed.ir import DINT_MAX, Node, Op, Program

__all__ = ["Scaling", "operand_scalings", "shared_scalings", "state_reads_in_place",
           "aliases", "pou_key"]

#: (operand, target frac, shift d, sharable): ``scale(value, d)`` brings the value to the
#: target frac. Not sharable: a scaling applied to something other than the operand's own
#: DINT value (a LINT numerator, a LINT product, a CAST's pre-limited local).
Scaling = tuple[Node, int, int, bool]


def pou_key(n: Node) -> str | None:
    """The POU a node is emitted in: its block's name, or None for the top level."""
    return n.block.name if n.block is not None else None


def _lint_numerator(n: Node, lint: bool) -> bool:
    a = n.args[0]
    m = n.attrs["num"]
    return lint and m > 0 and a.op is not Op.CONST and (a.type.mag << m) > DINT_MAX


def operand_scalings(n: Node, lint: bool = False) -> list[Scaling]:
    """The scalings of non-constant numeric operands that node ``n``'s statement performs
    (d != 0 only), in the order the emitter writes them, and the LINT product's
    post-scaling as a scaling of the node itself."""
    op = n.op
    out: list[Scaling] = []

    def want(a: Node, q: int, sharable: bool = True) -> None:
        if a.op is Op.CONST or a.is_bool or q == a.type.frac:
            return
        out.append((a, q, q - a.type.frac, sharable))

    if op is Op.MUL:
        a, b = n.args
        sa, sb = n.attrs["pre"]
        want(a, a.type.frac - sa)
        want(b, b.type.frac - sb)
        if n.attrs["post"]:
            out.append((n, n.type.frac, -n.attrs["post"], False))
    elif op is Op.DIV:
        a, b = n.args
        if _lint_numerator(n, lint):
            out.append((a, a.type.frac + n.attrs["num"], n.attrs["num"], False))
        else:
            want(a, a.type.frac + n.attrs["num"])
        want(b, b.type.frac - n.attrs["den"])
    elif op is Op.SQRT:
        want(n.args[0], n.args[0].type.frac + n.attrs["pre"])
    elif op is Op.CMP:
        for a in n.args:
            want(a, n.attrs["q"])
    elif op is Op.CAST:
        if n.is_bool:
            return out
        a = n.args[0]
        if "pre_limit" in n.attrs:
            if n.type.frac != a.type.frac:
                out.append((a, n.type.frac, n.type.frac - a.type.frac, False))
        else:
            want(a, n.type.frac)
    elif op in (Op.ADD, Op.SUB, Op.MIN, Op.MAX, Op.NEG, Op.ABS, Op.LIMIT):
        if not n.is_bool:
            for a in n.args:
                want(a, n.type.frac)
    elif op is Op.SEL:
        if not n.is_bool:
            for a in n.args[1:]:
                want(a, n.type.frac)
    return out


def shared_scalings(prog: Program, lint: bool = False) -> set[tuple[str | None, int, int]]:
    """The (POU, operand id, frac) scalings that more than one operand position of the same
    POU asks for."""
    uses: Counter = Counter()
    for n in prog.nodes:
        for a, q, _d, sharable in operand_scalings(n, lint):
            if sharable:
                uses[(pou_key(n), a.id, q)] += 1
    return {k for k, v in uses.items() if v > 1}


def state_reads_in_place(prog: Program) -> set[int]:
    """Ids of the STATE read nodes the ST references as the state variable itself."""
    commits = {st.next.id for st in prog.states}
    crossing = _crossing(prog, top_outputs=False)
    return {n.id for n in prog.nodes
            if n.op is Op.STATE and n.site is None and n.id not in commits
            and (n.block is None or n.id not in crossing)}


def _crossing(prog: Program, top_outputs: bool = True) -> set[int]:
    """Ids of the nodes used outside their POU (a block's VAR_OUTPUT) or as an output (a
    top-level node that is an output only when ``top_outputs``)."""
    out: set[int] = set()
    for n in prog.nodes:
        for a in n.args:
            if a.block is not n.block:
                out.add(a.id)
    for st in prog.states:
        if st.next.block is not st.block:
            out.add(st.next.id)
    for _name, n, _doc in prog.outputs:
        if top_outputs or n.block is not None:
            out.add(n.id)
    return out


def aliases(prog: Program) -> dict[int, Node]:
    """Node id -> the node whose variable the ST reads in its place (see the module
    docstring); never a saturation site, a state's next value or a value leaving its POU."""
    commits = {st.next.id for st in prog.states}
    crossing = _crossing(prog)
    out: dict[int, Node] = {}
    for n in prog.nodes:
        if (n.op is not Op.MUL or n.site is not None or n.id in commits or n.id in crossing
                or n.attrs["pre"] != (0, 0) or n.attrs["post"]):
            continue
        a, b = n.args
        if b.op is Op.CONST and b.attrs["value"] == 1 and a.op is not Op.CONST:
            out[n.id] = out.get(a.id, a)
    return out
