"""``tmv-ftc demo``: the whole chain in one command, on the embedded defaults.

1. **gains**: the observer gain file is loaded with ``firmware_model.gains.load_gains``; it is
   re-synthesised (``synthesize``) only when it is missing or stale for the parameter set. A
   fresh file is never rewritten.
2. **codegen**: the S7-1200 fixed-point ``ftc`` program is emitted as strict IEC 61131-3
   (``iec``), Siemens SCL (``scl``) and PLCopen XML (``plcopen``); iec and scl carry a replay
   test bench of N closed-loop E3 scans (``codegen.testbench``). The structural checks of
   ``codegen.checks`` run on each.
3. **ST verification**: the iec text is parsed by blark and run by the IEC-semantics
   interpreter (``codegen.interpreter.StProgram``); its test bench must end ``Done`` with
   0 mismatches against the Python executor.
4. **budget**: the S7-1200 cost of the program (``firmware_model.fixed.cost``), as
   ``tmv-ftc budget`` prints it, with the REAL profile build's share next to it. Over the
   50 % scan share it is reported as "not met" (in DINT this controller cannot fit 50 % on
   the CPU 1214C: ``python -m benchmarks.dint_floor``), and is not a failure of the demo.
5. **HIL**: E3 in lockstep over the python-can ``virtual`` bus (``hil.can.harness``) with
   ``ftc-fixed``, ``pid`` and ``smc``, in worker processes.
6. **report**: ``report.md``, a self-contained ``report.html`` (figures embedded as base64),
   ``report.json`` and ``figures/*.png`` in the output directory.

The demo fails (``DemoResult.ok`` false, exit status 1) when one of its own checks fails:
synthesis, codegen, ST verification, a HIL run that does not complete, or the report. With
``params`` other than the defaults (``--params``, ``firmware_model.params_file``) the gain file
is ``<out>/gains.json`` and the committed one is not touched.

This module is the run and its bookkeeping (``DemoConfig``, ``Check``, ``DemoResult``,
``run_demo`` and one function per step); the work of each step is in
``hil.report.demo_steps``, the report in ``hil.report.demo_report``, the figures in
``hil.report.plots``. The names of those two modules that callers use are re-exported here.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
import traceback
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from firmware_model.fixed.targets import S7_1200_REAL
from firmware_model.params import DEFAULT, params_hash
from firmware_model.params_file import load_params
from firmware_model.programs import ftc as ftc_program
from firmware_model.programs.registry import program_gains
from firmware_model.version import version
from hil.report.demo_report import report_tables, write_report
from hil.report.demo_steps import (
    budget_of,
    check_gain_file,
    ensure_gains,
    gains_path_for,
    generate_code,
    hil_job,
    verify_iec,
)
from hil.report.outputs import OutputDir
from hil.sim.scenarios import resolve_scenario

__all__ = ["DemoConfig", "DemoResult", "Check", "run_demo", "ensure_gains", "check_gain_file",
           "HIL_CONTROLLERS", "QUICK", "FULL", "write_report", "report_tables",
           "default_workers"]

#: The controllers driven over the bus.
HIL_CONTROLLERS = ("ftc-fixed", "pid", "smc")
#: Run lengths: HIL duration [s] (None: the scenario's, 120 s for E3) and test-bench scans.
FULL = {"duration": None, "testbench_cycles": 2000}
QUICK = {"duration": 40.0, "testbench_cycles": 300}
#: Status words of a check.
PASS, FAIL, NOT_MET, SKIPPED = "pass", "FAIL", "not met", "skipped"
#: The checks, in the order of the summary.
CHECKS = ("synthesis", "codegen", "ST verification", "S7-1200 budget", "HIL", "report")
#: What the report writes (claimed in the output directory before it is written).
REPORT_FILES = ("report.md", "report.html", "report.json", "figures/tracking.png",
                "figures/eta_hat.png", "figures/budget.png")


@dataclass
class DemoConfig:
    out: Path = Path("demo-out")
    quick: bool = False
    scenario: str = "E3"
    #: a parameter override file (None: the defaults)
    params_file: str | None = None
    seed: int = 0
    workers: int = 2
    controllers: tuple[str, ...] = HIL_CONTROLLERS
    #: overrides of the run lengths (tests)
    duration: float | None = None
    testbench_cycles: int | None = None
    #: write into an ``out`` that holds files the demo did not write (they are kept;
    #: ``hil.report.outputs``)
    force: bool = False
    #: the simulated vehicle of the HIL runs (``hil.sim.plants``; issue 19: the truth plant)
    plant: str = "truth"


@dataclass
class Check:
    name: str
    status: str = SKIPPED
    detail: str = ""
    seconds: float = 0.0
    #: False: reported only (the S7-1200 budget), never a failure of the demo
    required: bool = True

    @property
    def failed(self) -> bool:
        return self.required and self.status != PASS

    def to_json(self) -> dict:
        return {"name": self.name, "status": self.status, "detail": self.detail,
                "seconds": round(self.seconds, 2), "required": self.required}


@dataclass
class DemoResult:
    config: DemoConfig
    checks: list[Check] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    codegen: dict = field(default_factory=dict)
    verification: dict = field(default_factory=dict)
    budget: dict = field(default_factory=dict)
    hil: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    wall_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return not any(c.failed for c in self.checks)

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if c.failed]

    def to_json(self) -> dict:
        return {"ok": self.ok, "failed": self.failed, "quick": self.config.quick,
                "out": str(self.config.out), "wall_time_s": round(self.wall_time_s, 2),
                "info": self.info, "checks": [c.to_json() for c in self.checks],
                "gains": self.gains, "codegen": self.codegen,
                "verification": self.verification, "budget": self.budget, "hil": self.hil,
                "files": self.files}


# ------------------------------------------------------------------------------ the run
def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


class _Progress:
    """The demo's progress on stderr (rich): one line per step, or nothing."""

    def __init__(self, show: bool):
        self.bar = None
        if show:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            self.bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                                TextColumn("{task.fields[note]}"), TimeElapsedColumn(),
                                console=Console(stderr=True), transient=False)
        self.tasks: dict = {}

    def add(self, key: str, description: str) -> None:
        if self.bar is not None:
            self.tasks[key] = self.bar.add_task(description, total=1, note="")

    def done(self, key: str, note: str) -> None:
        if self.bar is not None:
            self.bar.update(self.tasks[key], completed=1, note=note)


@contextmanager
def _checking(check: Check) -> Iterator[Check]:
    """The body of a step: its time goes to ``check.seconds``, and an exception fails the
    check with its type and message instead of ending the demo."""
    t0 = time.perf_counter()
    try:
        yield check
    except Exception as exc:  # noqa: BLE001 - reported as the failed check
        check.status, check.detail = FAIL, f"{type(exc).__name__}: {exc}"
    finally:
        check.seconds = time.perf_counter() - t0


@dataclass
class _Run:
    """What the steps of one demo share."""

    cfg: DemoConfig
    res: DemoResult
    out: Path
    out_dir: OutputDir
    params: object
    gains_path: Path
    scenario: object
    duration: float | None
    cycles: int
    progress: _Progress
    checks: dict[str, Check] = field(default_factory=dict)
    gainset: object = None
    gen: dict | None = None
    pool: ProcessPoolExecutor | None = None
    futures: dict = field(default_factory=dict)
    t_hil: float = 0.0


def run_demo(cfg: DemoConfig, show_progress: bool = True) -> DemoResult:
    """Run every step; never raises for a failing step (it becomes a failed check)."""
    t_start = time.perf_counter()
    run = _prepare(cfg, _Progress(show_progress))
    if run.progress.bar is not None:
        run.progress.bar.start()
    try:
        _add_tasks(run)
        _gains_step(run)
        _start_hil(run)  # the HIL runs go on in the workers while the code is generated here
        _codegen_step(run)
        _verify_step(run)
        _budget_step(run)
        _hil_step(run)
        _report_step(run, t_start)
    finally:
        if run.pool is not None:
            run.pool.shutdown(wait=True, cancel_futures=True)
        if run.progress.bar is not None:
            run.progress.bar.stop()
    run.res.wall_time_s = time.perf_counter() - t_start
    return run.res


def _prepare(cfg: DemoConfig, progress: _Progress) -> _Run:
    """The run's inputs: lengths, parameters, gain file, scenario; ``res.info``; the checks."""
    res = DemoResult(cfg)
    out = Path(cfg.out)
    out_dir = OutputDir(out, written_by="tmv-ftc demo", force=cfg.force)
    lengths = QUICK if cfg.quick else FULL
    duration = cfg.duration if cfg.duration is not None else lengths["duration"]
    cycles = cfg.testbench_cycles or lengths["testbench_cycles"]
    params = load_params(cfg.params_file) if cfg.params_file else DEFAULT
    gains_path = gains_path_for(params, out)
    if gains_path.parent == out:
        out_dir.path(gains_path.name)  # claimed before it is written
    scenario = resolve_scenario(cfg.scenario)
    if duration is not None:
        duration = min(duration, scenario.duration)
    res.info = {"version": version(), "scenario": scenario.name,
                "scenario_description": scenario.description,
                "paper_result": scenario.paper_result, "seed": cfg.seed, "plant": cfg.plant,
                "params_file": cfg.params_file, "params_hash": params_hash(params),
                "hil_duration_s": duration if duration is not None else scenario.duration,
                "testbench_cycles": cycles, "mode": "quick" if cfg.quick else "full",
                "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                "vehicle": {k: getattr(params.vehicle, k) for k in ("M", "I", "B", "tau_max")}}
    run = _Run(cfg, res, out, out_dir, params, gains_path, scenario, duration, cycles, progress)
    run.checks = {name: Check(name) for name in CHECKS}
    run.checks["S7-1200 budget"].required = False
    res.checks = list(run.checks.values())
    return run


def _add_tasks(run: _Run) -> None:
    add = run.progress.add
    add("gains", "gain file")
    add("codegen", "generate iec/scl/plcopen")
    add("verify", f"verify iec (blark replay, {run.cycles} scans)")
    add("budget", "S7-1200 budget")
    for name in run.cfg.controllers:
        add(f"hil:{name}", f"HIL {run.scenario.name} {name} (lockstep, virtual)")
    add("report", "report")


def _gains_step(run: _Run) -> None:
    """1. The gain file: loaded, or synthesised when missing or stale."""
    with _checking(run.checks["synthesis"]) as c:
        run.gainset, action = ensure_gains(run.params, run.gains_path)
        gs = run.gainset
        c.status = PASS
        c.detail = f"{action} ({run.gains_path.name}, gain hash {gs.gains_hash})"
        run.res.gains = {"path": str(run.gains_path), "action": action,
                         "gains_hash": gs.gains_hash, "params_hash": gs.params_hash}
    run.progress.done("gains", c.status if c.status != PASS else run.res.gains["action"])


def _start_hil(run: _Run) -> None:
    """2. The HIL jobs, submitted to worker processes (nothing without a gain set)."""
    if run.gainset is None:
        return
    cfg = run.cfg
    run.pool = ProcessPoolExecutor(max_workers=max(1, min(cfg.workers, len(cfg.controllers))),
                                   mp_context=multiprocessing.get_context("spawn"))
    run.t_hil = time.perf_counter()
    for name in cfg.controllers:
        run.futures[name] = run.pool.submit(hil_job, name, cfg.scenario, run.params,
                                            str(run.gains_path), run.duration, cfg.seed,
                                            cfg.plant)


def _codegen_step(run: _Run) -> None:
    """3. iec, scl and plcopen into ``st/``, with their structural checks."""
    with _checking(run.checks["codegen"]) as c:
        if run.gainset is None:
            c.status, c.detail = FAIL, "no gain set"
        else:
            gen = generate_code(run.params, run.gainset, run.out_dir, run.cfg.scenario,
                                run.cycles, run.cfg.seed)
            run.gen = gen
            bad = {d: p for d, p in gen["problems"].items() if p}
            n_files = sum(len(f) for f in gen["texts"].values())
            c.status = FAIL if bad else PASS
            c.detail = (f"{n_files} files in st/iec, st/scl, st/plcopen; structural checks "
                        + ("; ".join(f"{d}: {p[0]}" for d, p in bad.items()) if bad
                           else "clean"))
            run.res.codegen = {"files": {d: sorted(f) for d, f in gen["texts"].items()},
                               "manifests": gen["manifests"], "problems": gen["problems"],
                               "gain_hash": gen["program"].gains_hash,
                               "header_line": next(ln.strip() for ln in gen["texts"]["iec"][
                                   "ftc.st"].splitlines() if "Generator:" in ln)}
    run.progress.done("codegen", c.status)


def _verify_step(run: _Run) -> None:
    """4. The iec test bench through blark and the IEC interpreter: 0 mismatches."""
    with _checking(run.checks["ST verification"]) as c:
        if run.gen is None:
            c.status, c.detail = FAIL, "no generated code"
        else:
            prog = run.gen["program"]
            v = verify_iec(run.gen["texts"]["iec"][f"{prog.name}.st"], f"TB_{prog.name}",
                           len(run.gen["vectors"]))
            run.res.verification = v
            ok = v["done"] and v["cycles_run"] == v["cycles"] and v["mismatches"] == 0
            c.status = PASS if ok else FAIL
            c.detail = (f"{v['cycles_run']} of {v['cycles']} scans replayed, "
                        f"{v['mismatches']} mismatches"
                        + ("" if v["mismatches"] == 0 else
                           f" (first at scan {v['first_mismatch']})"))
    run.progress.done("verify", c.status)


def _budget_step(run: _Run) -> None:
    """5. The S7-1200 budget, reported only (DINT cannot meet 50 % with this controller,
    docs/firmware.md)."""
    with _checking(run.checks["S7-1200 budget"]) as c:
        if run.gen is not None:
            real_prog = ftc_program.build(run.params, program_gains("ftc"), S7_1200_REAL,
                                          gainset=run.gainset)
            b = budget_of(run.gen["program"], real_prog)
            run.res.budget = b
            pct = 100 * b["share_of_period"]
            if b["within_budget"]:
                c.status = PASS
                c.detail = f"{pct:.1f} % of the {b['period_ms']:g} ms scan (limit " \
                    f"{100 * b['max_share']:.0f} %), {b['memory_bytes']} B"
            else:
                c.status = NOT_MET
                real = b.get("real_share_of_period")
                c.detail = (f"DINT {pct:.1f} % of the {b['period_ms']:g} ms scan, limit "
                            f"{100 * b['max_share']:.0f} %"
                            + (f"; the REAL profile {100 * real:.1f} %" if real else "")
                            + ": reported, not a demo failure (docs/firmware.md)")
    run.progress.done("budget", c.status)


def _hil_step(run: _Run) -> None:
    """6. The HIL results, as the workers finish them."""
    c, res, errors = run.checks["HIL"], run.res, []
    for name, fut in run.futures.items():
        try:
            r = fut.result()
            res.runs[name] = r["run"]
            res.hil[name] = {**r["summary"], "events": r["events"]}
            s = r["summary"]
            run.progress.done(f"hil:{name}", f"max e_p {s['max_pos_err_ss_m']:.3f} m, "
                              f"{s['frames_sent']} frames")
        except Exception as exc:  # noqa: BLE001 - a crashed run is a failed check
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
            res.hil[name] = {"error": "".join(traceback.format_exception_only(exc)).strip()}
            run.progress.done(f"hil:{name}", "crashed")
    if not run.futures:
        c.status, c.detail = FAIL, "not run (no gain set)"
        return
    c.seconds = time.perf_counter() - run.t_hil
    bad_metric = [n for n, s in res.hil.items() if "error" not in s and
                  not math.isfinite(s.get("max_pos_err_ss_m", math.nan))]
    if errors or bad_metric:
        c.status = FAIL
        c.detail = "; ".join(errors + [f"{n}: non-finite error" for n in bad_metric])
    else:
        c.status = PASS
        c.detail = f"{len(run.futures)} runs completed ({', '.join(run.futures)}), " \
            f"{res.info['hil_duration_s']:g} s each"


def _report_step(run: _Run, t_start: float) -> None:
    """7. The report, written twice: with the figures, then once more so that its JSON and
    tables carry the final time and status; then the output directory's manifest."""
    res, out, out_dir = run.res, run.out, run.out_dir
    res.wall_time_s = time.perf_counter() - t_start
    for rel in REPORT_FILES:
        out_dir.path(rel)  # claimed before they are written (finish drops the unwritten)
    with _checking(run.checks["report"]) as c:
        res.files = write_report(res, out)
        c.status, c.detail = PASS, ", ".join(str(Path(p).relative_to(out))
                                             for p in res.files.values()
                                             if str(p).endswith((".md", ".html")))
    res.wall_time_s = time.perf_counter() - t_start
    if c.status == PASS:
        with _checking(Check("report (final)")) as final:
            res.files = write_report(res, out, figures=False)
        if final.status == FAIL:
            c.status, c.detail = FAIL, final.detail
    run.progress.done("report", c.status)
    out_dir.current = {r for r in out_dir.current if (out / r).is_file()}
    for p in res.files.values():  # whatever else the report wrote is the demo's too
        if Path(p).is_file() and Path(p).resolve().is_relative_to(out.resolve()):
            out_dir.path(Path(p).resolve().relative_to(out.resolve()).as_posix())
    out_dir.finish()
