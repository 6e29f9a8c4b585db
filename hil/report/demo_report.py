"""The report of ``tmv-ftc demo`` (``hil.report.demo``): its tables as strings, one source
for the Markdown, the HTML and the terminal (``report_tables``), and ``write_report``:
``report.md``, a self-contained ``report.html`` (figures embedded as base64),
``report.json`` and ``figures/*.png`` (``hil.report.plots``). It reads a ``DemoResult``
and writes nothing else.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from pathlib import Path

import numpy as np

from hil.report.demo_steps import eta_window
from hil.report.plots import plot_budget, plot_eta_hat, plot_tracking

__all__ = ["report_tables", "write_report"]


def _num(v, spec=".3f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec) if math.isfinite(v) else str(v)
    return str(v)


def report_tables(res) -> dict[str, tuple[list[str], list[list[str]]]]:
    """The report's tables as (header, rows) of strings: one source for md, html and tty."""
    t = {}
    t["summary"] = (["check", "result", "detail", "time [s]"],
                    [[c.name, c.status + ("" if c.required else " (reported only)"),
                      c.detail, f"{c.seconds:.1f}"] for c in res.checks])
    rows = []
    for name, s in res.hil.items():
        if "error" in s:
            rows.append([name, "crashed: " + s["error"]] + ["-"] * 5)
            continue
        eta = s.get("eta_hat_mean")
        hd = s.get("max_heading_err_ss_rad")
        rows.append([name, _num(s["max_pos_err_ss_m"]), _num(s["rms_pos_err_ss_m"]),
                     _num(None if hd is None else math.degrees(hd), ".2f"),
                     _num(s.get("settling_time_s"), ".1f"),
                     "-" if not eta else f"{eta[0]:.3f} / {eta[1]:.3f}",
                     _num(s.get("job_wall_time_s"), ".1f")])
    win = next((s.get("window_s") for s in res.hil.values() if "window_s" in s), None)
    wtxt = f" ({win[0]:g}-{win[1]:g} s)" if win else ""
    ew = next((s.get("eta_hat_window_s") for s in res.hil.values()
               if s.get("eta_hat_window_s")), None)
    etxt = f"η̂ L / R, mean {ew[0]:g}-{ew[1]:g} s" if ew else "η̂ L / R"
    t["hil"] = (["controller", f"max e_p{wtxt} [m]", f"RMS e_p{wtxt} [m]",
                 f"max e_θ{wtxt} [deg]", "settle [s]", etxt, "wall [s]"], rows)
    rows = []
    for name, s in res.hil.items():
        if "error" in s:
            continue
        rows.append([name, str(s["frames_sent"]), str(s["frames_received"]),
                     str(s["frames_dropped"]), str(sum(s["e2e_errors"].values())),
                     str(sum(s["malformed"].values())), str(s.get("tx_errors", 0)),
                     str(s.get("values_clamped", 0)), str(s["scans"]),
                     str(s["safe_state_entries"]), _num(s["time_in_safe_state_s"], "g"),
                     s.get("controller_mode", "-")])
    # values_clamped: values the codec limited to their DBC signal range (a torque beyond
    # +-100 N m, a position beyond +-1000 m); a vehicle that needs it is refused up front
    t["bus"] = (["controller", "frames sent", "received", "dropped", "E2E errors", "malformed",
                 "tx errors", "values clamped", "scans", "safe-state entries",
                 "in safe state [s]", "mode"], rows)
    b = res.budget
    rows = []
    for blk in b.get("blocks", []):
        ins = blk["instructions"]
        name = blk["name"] if blk.get("period_scans", 1) == 1 else \
            f"{blk['name']} ({blk['period_ms']:g} ms, slot {blk['phase']})"
        rows.append([name, str(sum(blk["ops"].values())), str(ins.get("word", 0)),
                     str(ins.get("real", 0)), str(ins.get("bit", 0)), f"{blk['time_us']:.1f}",
                     f"{100 * blk['share_of_period']:.1f} %", str(blk["state_bytes"])])
    if b:
        rows.append(["worst scan" if b.get("hyperperiod_scans", 1) > 1 else "total",
                     "-", "-", "-", "-", f"{b['total_us']:.1f}",
                     f"{100 * b['share_of_period']:.1f} %", str(b["state_bytes"])])
    t["budget"] = (["block", "IR ops", "word ins", "real ins", "bit ins", "time [us]", "of scan",
                    "state [B]"], rows)
    v = res.verification
    t["verification"] = (["test bench", "scans", "replayed", "done", "mismatches",
                          "parse [s]", "replay [s]"],
                         [["TB_ftc (iec, blark + IEC interpreter)", str(v["cycles"]),
                           str(v["cycles_run"]), str(v["done"]), str(v["mismatches"]),
                           str(v["parse_s"]), str(v["replay_s"])]] if v else [])
    rows = []
    for d, m in res.codegen.get("manifests", {}).items():
        probs = res.codegen["problems"].get(d)
        rows.append([d, ", ".join(m["files"]), str(m["testbench_cycles"]),
                     "clean" if not probs else f"{len(probs)} problems: {probs[0]}"])
    t["codegen"] = (["dialect", "files", "test-bench scans", "structural check"], rows)
    return t


def _md_table(head, rows) -> str:
    def esc(s):
        return str(s).replace("|", "\\|")

    lines = ["| " + " | ".join(esc(h) for h in head) + " |",
             "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _html_table(head, rows) -> str:
    h = "".join(f"<th>{html.escape(str(x))}</th>" for x in head)
    body = []
    for r in rows:
        cells = []
        for x in r:
            cls = {"pass": "ok", "FAIL": "bad", "not met (reported only)": "warn"}.get(str(x))
            cells.append(f"<td class='{cls}'>{html.escape(str(x))}</td>" if cls
                         else f"<td>{html.escape(str(x))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{h}</tr></thead><tbody>{''.join(body)}</tbody></table>"


_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
color:#222}table{border-collapse:collapse;margin:0.6em 0 1.2em}th,td{border:1px solid #ccc;
padding:3px 8px;text-align:right;font-size:14px}th{background:#f2f2f2}td:first-child{
text-align:left}td.ok{background:#dff0d8}td.bad{background:#f2dede;font-weight:bold}
td.warn{background:#fcf8e3}img{max-width:100%;border:1px solid #eee}code{background:#f6f6f6}
.verdict{font-size:1.2em;font-weight:bold}"""


def _figures(res, out: Path, draw: bool) -> dict[str, Path]:
    """The report's figures that this result has data for, drawn when ``draw``."""
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path] = {}
    runs = [res.runs[n] for n in res.runs]
    if runs:
        figs["tracking"] = fig_dir / "tracking.png"
        if "ftc-fixed" in res.runs:
            figs["eta_hat"] = fig_dir / "eta_hat.png"
    if res.budget:
        figs["budget"] = fig_dir / "budget.png"
    if draw:
        if "tracking" in figs:
            plot_tracking(runs, figs["tracking"],
                          title=f"HIL {res.info['scenario']} over the virtual CAN bus (lockstep)")
        if "eta_hat" in figs:
            run = res.runs["ftc-fixed"]
            plot_eta_hat(run, figs["eta_hat"], eta_window(run.trace.t))
        if "budget" in figs:
            plot_budget(res.budget, figs["budget"])
    return figs


def _budget_note(res) -> str:
    """The budget section's text when the DINT program is over its share of the scan."""
    if not (res.budget and not res.budget["within_budget"]):
        return ""
    real = res.budget.get("real_share_of_period")
    return (f"**S7-1200 budget: not met in DINT.** The fixed-point program takes "
            f"{100 * res.budget['share_of_period']:.1f} % of the "
            f"{res.budget['period_ms']:g} ms scan against the "
            f"{100 * res.budget['max_share']:.0f} % limit"
            + (f"; its REAL profile build (`tmv-ftc codegen --target "
               f"s7-1200-real`) takes {100 * real:.1f} %" if real else "")
            + ". On the CPU 1214C this controller cannot fit 50 % in DINT: "
              "`python -m benchmarks.dint_floor` puts the floor at 52 % "
              "(docs/firmware.md). Reported here, not counted as a failure of the "
              "demo.")


_CAPTIONS = {
    "tracking": "(a) trajectories against the reference, (b) position error (log scale, "
                "0.1 m dotted), (c) heading error, over the CAN bus",
    "eta_hat": "actuator efficiency η̂ estimated by the PLC program against the plant's "
               "true η",
    "budget": "S7-1200 scan time of the program (data-sheet instruction times): the "
              "blocks stacked into the total, against the limit for the whole program",
}


def _sections(res) -> list[tuple[str, str, str | None, list[str]]]:
    """(title, text, table key or None, figure keys after it) of every section."""
    info = res.info
    verdict = ("all checks of the demo passed" if res.ok else
               f"FAILED: {', '.join(res.failed)}")
    hil_title = f"HIL: {info['scenario']} in lockstep over the virtual bus"
    return [
        ("Summary", f"**{verdict}** (total {res.wall_time_s:.1f} s, {info['mode']} mode)",
         "summary", []),
        ("Gain file", f"`{res.gains.get('path', '-')}`: {res.gains.get('action', '-')}; gain "
                      f"hash `{res.gains.get('gains_hash', '-')}`, parameter hash "
                      f"`{info['params_hash']}`.", None, []),
        ("Generated Structured Text", "In `st/<dialect>/`; every header carries "
                                      f"`{res.codegen.get('header_line', '-')}`.", "codegen",
         []),
        ("Verification of the iec code", "blark parses the generated iec text; the "
         "IEC-semantics interpreter runs the replay test bench, which compares every output and "
         "OVERFLOW with the Python executor, scan by scan.", "verification", []),
        ("S7-1200 budget", _budget_note(res) or ("Within the budget." if res.budget else
                                                 "Not measured: the budget check did not run "
                                                 "(see the summary)."), "budget", ["budget"]),
        (hil_title,
         f"{info['scenario_description'].rstrip('.')}. Seed {info['seed']}, "
         f"{info['hil_duration_s']:g} s simulated. "
         + (f"The paper reports: {info['paper_result'].rstrip('.')}." if info["paper_result"]
            else "The paper reports no result for this scenario.")
         + " Heading errors in degrees; η̂ is the mean over the window its column names.",
         "hil", ["tracking", "eta_hat"]),
        ("Bus statistics", "Frames counted at the nodes; E2E errors and malformed frames as "
                           "the receivers classified them (docs/hil.md).", "bus", []),
    ]


def _render(res, out: Path, figs: dict[str, Path]) -> tuple[str, str]:
    """The Markdown and the HTML page of the report."""
    tables = report_tables(res)
    info = res.info
    head = (f"tmv-ftc {info['version']}, {info['date']}; scenario {info['scenario']}, "
            f"vehicle M = {info['vehicle']['M']:g} kg, B = {info['vehicle']['B']:g} m, "
            f"τ_max = {info['vehicle']['tau_max']:g} N m"
            + (f" (parameters from `{info['params_file']}`)" if info["params_file"] else
               " (embedded defaults)"))
    md = ["# tmv-ftc demo report", "", head, ""]
    body = [f"<h1>tmv-ftc demo report</h1><p>{html.escape(head)}</p>"]
    for title, text, tkey, fig_keys in _sections(res):
        md += [f"## {title}", "", text, ""]
        body.append(f"<h2>{html.escape(title)}</h2>")
        body.append(f"<p class='{'verdict' if title == 'Summary' else ''}'>"
                    f"{_inline_md(text)}</p>")
        if tkey:
            hd, rows = tables[tkey]
            md += [_md_table(hd, rows), ""]
            body.append(_html_table(hd, rows))
        for fk in fig_keys:
            if fk in figs and figs[fk].exists():
                rel = figs[fk].relative_to(out).as_posix()
                md += [f"![{_CAPTIONS[fk]}]({rel})", "", f"*{_CAPTIONS[fk]}*", ""]
                data = base64.b64encode(figs[fk].read_bytes()).decode("ascii")
                body.append(f"<figure><img alt='{html.escape(fk)}' "
                            f"src='data:image/png;base64,{data}'><figcaption>"
                            f"{html.escape(_CAPTIONS[fk])}</figcaption></figure>")
    md += ["Produced by `tmv-ftc demo" + (" --quick" if res.config.quick else "") + "`.", ""]
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>tmv-ftc demo "
            f"report</title><style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n")
    return "\n".join(md), page


def write_report(res, out: Path, figures: bool = True) -> dict:
    """report.md, report.html (figures embedded), report.json and figures/*.png; with
    ``figures`` false the figures already written are reused (the second, final write)."""
    out = Path(out)
    figs = _figures(res, out, figures)
    md, page = _render(res, out, figs)
    files = {"markdown": out / "report.md", "html": out / "report.html",
             "json": out / "report.json"}
    files["markdown"].write_text(md, encoding="utf-8")
    files["html"].write_text(page, encoding="utf-8")
    files["json"].write_text(json.dumps(res.to_json(), indent=2, default=_json_default) + "\n",
                             encoding="utf-8")
    for k, p in figs.items():
        files[f"figure:{k}"] = p
    return {k: str(v) for k, v in files.items()}


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    return repr(o)


def _inline_md(text: str) -> str:
    """`code` and **bold** of the section texts, HTML-escaped."""
    s = html.escape(text)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)
