"""What every ``tmv-ftc`` subcommand shares: the tables (``print_table``, ``SIM_COLUMNS``),
JSON without NaN (``finite_json``), the run check (``validate_run``), name lists
(``split_names``), the progress bar, the version, and the error classes (``UserError``,
``UsageError``, from ``firmware_model.errors``). The conventions are in ``hil.cli``.
"""

from __future__ import annotations

import math
import re

from firmware_model.errors import UsageError, UserError
from firmware_model.version import version

__all__ = ["UsageError", "UserError", "finite_json", "validate_run", "version", "print_table",
           "SIM_COLUMNS", "split_names", "progress_bar"]


def finite_json(obj, path: str = "", bad: list | None = None):
    """``obj`` with every non-finite float replaced by None (JSON has no NaN or Infinity);
    the dotted keys replaced are appended to ``bad``."""
    if isinstance(obj, dict):
        return {k: finite_json(v, f"{path}.{k}" if path else str(k), bad)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v, f"{path}[{i}]", bad) for i, v in enumerate(obj)]
    import numpy as np  # lazy: this module serves tmv-ftc --help, which needs no numpy

    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        if bad is not None:
            bad.append(path)
        return None
    return obj


def validate_run(scenario_arg: str, controller: str, faults: str | None = None,
                 duration: float | None = None, params=None):
    """The common validation of a run (simulate, hil): the scenario (a name or a file), its
    fault file, the controller, and the reference against the vehicle's envelope over the
    run (``params``: the vehicle, default the embedded one). Returns (scenario, controller
    object)."""
    from firmware_model.controllers import make_controller
    from firmware_model.params import DEFAULT
    from hil.sim.faults import FaultSchedule
    from hil.sim.scenarios import check_reference, resolve_scenario

    params = DEFAULT if params is None else params
    scenario = resolve_scenario(scenario_arg)
    if faults:
        scenario = scenario.with_faults(FaultSchedule.load(faults))
    ctrl = make_controller(controller, params)
    check_reference(scenario, params, duration)
    return scenario, ctrl


def _fmt(v) -> str:
    """A table cell: 4 significant digits, but every digit of the integer part (28007.4 reads
    28007, not 2.801e+04); None is "-"."""
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.0f}" if 1e4 <= abs(v) < 1e15 else f"{v:.4g}"
    return str(v)


_ONE = r"([+-]?(\d[\d,]*(\.\d*)?|\.\d+)([eE][+-]?\d+)?( ?%)?|-|[+-]?(nan|inf))"
#: a number, or numbers joined by " / " ("0.995 / 0.601"): never wrapped
_NUMBER = re.compile(rf"{_ONE}( / {_ONE})*")


def _window_text(rows: list[dict]) -> str:
    """"30-120 s" from the rows' ``window_s`` (the first row that has one), "" without."""
    for r in rows:
        w = r.get("window_s")
        if w:
            return f"{w[0]:g}-{w[1]:g} s"
    return ""


def _column_widths(cells: list[list[str]], headers: list[str], width: int):
    """Column groups and widths so that no cell is ever cut: a column of numbers is as wide
    as its widest number, a text column as its longest word, a header as its longest word
    (headers wrap at spaces). Spare width goes to the columns whose header or text would
    wrap, least missing first. When even that does not fit ``width``, the columns are split
    into several tables, each repeating the first column."""
    from rich.cells import cell_len

    n = len(headers)
    numeric = [all(_NUMBER.fullmatch(r[j]) for r in cells) for j in range(n)]

    def words(text):
        return max((cell_len(w) for w in text.split()), default=1)

    need = [max([words(headers[j])] + [cell_len(r[j]) if numeric[j] else words(r[j])
                                       for r in cells]) for j in range(n)]
    full = [max([cell_len(headers[j])] + [cell_len(r[j]) for r in cells]) for j in range(n)]

    def cost(cols):  # rich: 1 space of padding either side, a border left of each and at the end
        return sum(need[j] + 3 for j in cols) + 1

    groups, cur = [], [0]
    for j in range(1, n):
        if cost(cur + [j]) > width and len(cur) > 1:
            groups.append(cur)
            cur = [0, j]
        else:
            cur.append(j)
    groups.append(cur)
    def lines(text, w):  # greedy word wrap, as rich does it
        n_lines, used = 1, 0
        for word in text.split():
            k = cell_len(word)
            if used and used + 1 + k > w:
                n_lines, used = n_lines + 1, k
            else:
                used += k + (1 if used else 0)
        return n_lines

    out = []
    for cols in groups:
        w = {j: need[j] for j in cols}
        spare = width - cost(cols)
        # one character at a time to the column whose header (or text) wraps into the most
        # lines, so that the header block stays as low as the width allows
        while spare > 0:
            grow = [j for j in cols if w[j] < full[j]]
            if not grow:
                break
            j = max(grow, key=lambda j: (max([lines(headers[j], w[j])]
                                              + [lines(r[j], w[j]) for r in cells]),
                                         -(full[j] - w[j]), -j))
            w[j] += 1
            spare -= 1
        out.append([(j, w[j]) for j in cols])
    return out, numeric


def print_table(rows: list[dict], columns: list[tuple], title: str | None = None,
                console=None) -> None:
    """A terminal table (rich) that never cuts a number: columns as ``(key, header)`` or
    ``(key, header, convert)`` (``convert`` maps the value, e.g. ``math.degrees``); "{window}"
    in a header reads the rows' metric window (``window_s``: "30-120 s"). Headers wrap at
    spaces; a table too wide for the terminal is split into several (:func:`_column_widths`).
    ``console``: a ``rich.console.Console`` (default: the terminal's)."""
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    console = console or Console()
    win = _window_text(rows)
    headers = [" ".join(c[1].replace("{window}", win).split()) for c in columns]
    cells = []
    for row in rows:
        line = []
        for c in columns:
            v = row.get(c[0])
            if len(c) > 2 and v is not None and not isinstance(v, str):
                v = c[2](v)
            line.append(_fmt(v))
        cells.append(line)
    groups, numeric = _column_widths(cells, headers, console.width)
    for g, cols in enumerate(groups):
        part = "" if len(groups) == 1 else f" ({g + 1}/{len(groups)})"
        table = Table(title=None if title is None else title + part)
        for j, w in cols:
            # Text, not markup: "[m]" in a header is a unit, not a rich style tag
            table.add_column(Text(headers[j]), justify="right" if numeric[j] else "left",
                             width=w, overflow="fold")
        for line in cells:
            table.add_row(*[Text(line[j]) for j, _ in cols])
        console.print(table)


SIM_COLUMNS = [("scenario", "scenario"), ("controller", "controller"), ("seed", "seed"),
               ("max_pos_err_ss_m", "max e_p [m] {window}"),
               ("rms_pos_err_ss_m", "RMS e_p [m] {window}"),
               ("max_heading_err_ss_rad", "max e_θ [deg] {window}", math.degrees),
               ("settling_time_s", "settle [s]"), ("wall_time_s", "wall [s]")]


def split_names(value: str, allowed, what: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    for v in items:
        if v not in allowed:
            raise UsageError(f"unknown {what} {v!r}; expected one of {list(allowed)!r}")
    return items


def progress_bar(description: str):
    """A rich progress bar on stderr; returns (context manager, callback(k, n))."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    prog = Progress("[progress.description]{task.description}", BarColumn(),
                    MofNCompleteColumn(), TimeElapsedColumn(),
                    console=Console(stderr=True), transient=False)
    task = prog.add_task(description, total=None)

    def update(k, n):
        prog.update(task, completed=k, total=n)

    return prog, update
