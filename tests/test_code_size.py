"""Small modules (issue 17), read from the source (an AST walk, nothing is imported):

* no module of firmware_model, codegen or hil over ``MAX_MODULE_LINES`` (800) lines;
* no function (``def`` or ``async def``; a nested function or a method is counted on its own,
  and also inside the function that holds it) over ``MAX_FUNCTION_LINES`` (80) lines, from
  its ``def`` line to its last line, unless the comment block directly above its ``def`` (or
  above its decorators) has a line ``# long function: <reason>``, for example::

      # long function: the scan order of the blocks is the data flow; split, it hides it
      def build(...):

``PENDING`` lists the long functions of files that are being rewritten under other items
of issue 17; it is to be emptied, not added to.

Run by hand: ``python tests/test_code_size.py`` prints the largest modules, every function
over the limit with its line count (with its reason, pending or neither) and exits 1 when
one has neither.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("firmware_model", "codegen", "hil")
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 80
REASON = re.compile(r"^\s*#\s*long function:\s*\S")

#: long functions in files that others are rewriting now (issue 17), allowed for now:
#: "path::qualified name" -> its length in lines when it was listed (2026-12-18, commit
#: 0feab4d). The lead empties this: a function leaves it when it is split or carries its own
#: ``# long function:`` reason (``python tests/test_code_size.py`` names stale entries).
PENDING: dict = {}


class Long(NamedTuple):
    key: str        # "path::qualified name"
    line: int       # of the def
    lines: int      # def line to last line
    reason: str | None


def _has_reason(text: list[str], first: int) -> str | None:
    """The ``# long function:`` line of the comment block that ends on the line above
    ``first`` (1-based), or None."""
    i = first - 2
    while i >= 0 and text[i].lstrip().startswith("#"):
        if REASON.match(text[i]):
            return text[i].strip()
        i -= 1
    return None


def long_functions(source: str, name: str, limit: int = MAX_FUNCTION_LINES) -> list[Long]:
    """Every function of ``source`` (a module called ``name``) over ``limit`` lines."""
    text = source.splitlines()
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                qual = prefix + child.name
                n = child.end_lineno - child.lineno + 1
                if n > limit:
                    first = min([child.lineno] + [d.lineno for d in child.decorator_list])
                    out.append(Long(f"{name}::{qual}", child.lineno, n,
                                    _has_reason(text, first)))
                visit(child, qual + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source, name), "")
    return out


def sources() -> dict[str, str]:
    return {p.relative_to(ROOT).as_posix(): p.read_text(encoding="utf-8")
            for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


SOURCES = sources()


def module_sizes() -> dict[str, int]:
    return {name: len(src.splitlines()) for name, src in SOURCES.items()}


def all_long() -> list[Long]:
    return [f for name, src in SOURCES.items() for f in long_functions(src, name)]


def offenders(found: list[Long]) -> list[Long]:
    return [f for f in found if f.reason is None and f.key not in PENDING]


# -- the tree -------------------------------------------------------------------------------
def test_the_scan_sees_the_project():
    # the scan must find the packages and their functions, or the checks below prove nothing
    assert {"hil/can/remote.py", "codegen/emitter.py", "firmware_model/fixed/ir.py"} \
        <= set(SOURCES)
    assert len(SOURCES) > 100
    assert any(f.key == "hil/sim/truth.py::_truth_terms"
               for f in long_functions(SOURCES["hil/sim/truth.py"], "hil/sim/truth.py", 20))


def test_no_module_over_the_limit():
    big = {n: k for n, k in module_sizes().items() if k > MAX_MODULE_LINES}
    assert big == {}, f"modules over {MAX_MODULE_LINES} lines: {big}"


def test_no_long_function_without_a_reason():
    bad = [f"{f.key} (line {f.line}): {f.lines} lines" for f in offenders(all_long())]
    assert bad == [], (f"functions over {MAX_FUNCTION_LINES} lines without a "
                       f"'# long function: <reason>' comment above the def: {bad}")


# -- the rule can fail ------------------------------------------------------------------------
def _fn(name: str, body: int, head: str = "", indent: str = "") -> str:
    """A function of ``body + 1`` lines, after the lines of ``head``."""
    lines = [f"{indent}def {name}():"] + [f"{indent}    x = {i}" for i in range(body)]
    return head + "\n".join(lines) + "\n"


def test_a_long_function_is_found_and_a_short_one_is_not():
    src = _fn("short", 79) + _fn("long", 80) + "async " + _fn("along", 80)
    found = long_functions(src, "m.py")
    assert [(f.key, f.lines, f.reason) for f in found] == [("m.py::long", 81, None),
                                                          ("m.py::along", 81, None)]
    assert offenders(found) == found


def test_a_reason_above_the_def_or_its_decorators_excuses_it():
    src = (_fn("a", 90, "# long function: one table, read top to bottom\n")
           + _fn("b", 90, "# long function: the scan order\n# is the data flow\n@dec\n@dec2\n")
           + _fn("c", 90, "# long function:\n")          # no reason written
           + _fn("d", 90, "# long function: a reason\n\n")   # not directly above
           + _fn("e", 90, "x = 1  # long function: not a comment line\n"))
    found = {f.key.split("::")[1]: f for f in long_functions(src, "m.py")}
    assert found["a"].reason == "# long function: one table, read top to bottom"
    assert found["b"].reason == "# long function: the scan order"
    assert [f.key for f in offenders(list(found.values()))] == ["m.py::c", "m.py::d", "m.py::e"]


def test_nested_functions_and_methods_count_on_their_own():
    inner = _fn("inner", 85, indent="    ")
    src = "def outer():\n" + inner + "class K:\n" + _fn("method", 85, indent="    ")
    found = long_functions(src, "m.py")
    assert [(f.key, f.lines) for f in found] == [("m.py::outer", 87), ("m.py::outer.inner", 86),
                                                 ("m.py::K.method", 86)]
    # the outer one's reason does not excuse the inner one
    found = long_functions("# long function: a reason\n" + src, "m.py")
    assert [f.key for f in offenders(found)] == ["m.py::outer.inner", "m.py::K.method"]


def test_pending_names_functions_that_exist():
    # an entry that names no function of the tree is a typo (or the function is gone: then
    # remove the entry)
    known = {f.key for f in long_functions_in_pending_files()}
    assert set(PENDING) <= known, sorted(set(PENDING) - known)


def long_functions_in_pending_files() -> list[Long]:
    files = {k.split("::")[0] for k in PENDING}
    return [f for name in sorted(files) if name in SOURCES
            for f in long_functions(SOURCES[name], name, limit=0)]


def stale_pending() -> list[str]:
    """PENDING entries that are no longer long (split, renamed or removed)."""
    long = {f.key for f in all_long() if f.reason is None}
    return sorted(k for k in PENDING if k not in long)


def main() -> int:
    sizes = module_sizes()
    big = sorted(sizes.items(), key=lambda kv: -kv[1])
    over = [(n, k) for n, k in big if k > MAX_MODULE_LINES]
    print(f"{len(sizes)} modules in {', '.join(PACKAGES)}; the largest: "
          + ", ".join(f"{n} {k}" for n, k in big[:3]))
    print(f"modules over {MAX_MODULE_LINES} lines: {len(over)}")
    for n, k in over:
        print(f"  {n}: {k} lines")
    found = all_long()
    bad = offenders(found)
    print(f"functions over {MAX_FUNCTION_LINES} lines: {len(found)} ({len(bad)} without a "
          f"reason, {sum(f.key in PENDING and f.reason is None for f in found)} pending)")
    for f in sorted(found, key=lambda f: -f.lines):
        why = (f.reason if f.reason else "PENDING" if f.key in PENDING else "NO REASON")
        print(f"  {f.key} (line {f.line}): {f.lines} lines  [{why}]")
    stale = stale_pending()
    if stale:
        print(f"PENDING entries no longer long (remove them): {', '.join(stale)}")
    return 1 if over or bad else 0


if __name__ == "__main__":
    sys.exit(main())
