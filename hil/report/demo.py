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
"""

from __future__ import annotations

import base64
import html
import json
import math
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from codegen.checks import check_iec, check_scl, scl_block_names, validate_plcopen
from codegen.dialects import DIALECTS, emit
from codegen.emitter import generator_version
from codegen.interpreter import StProgram
from codegen.testbench import record_vectors
from firmware_model.controllers import make_controller
from firmware_model.fixed.cost import program_cost
from firmware_model.fixed.targets import S7_1200, S7_1200_REAL
from firmware_model.gains import (
    DEFAULT_GAINS_FILE,
    GainFileCorruptError,
    GainFileMissingError,
    GainFileStaleError,
    load_gains,
    synthesize,
)
from firmware_model.params import DEFAULT, params_hash
from firmware_model.params_file import load_params
from firmware_model.programs import ftc as ftc_program
from firmware_model.programs.registry import make_fixed_controller, program_gains
from firmware_model.version import version
from hil.can.harness import HilConfig, run_hil
from hil.report.outputs import OutputDir
from hil.report.plots import plot_tracking
from hil.sim.metrics import estimate_summary
from hil.sim.scenarios import resolve_scenario
from hil.sim.vectors import record_input_rows

__all__ = ["DemoConfig", "DemoResult", "Check", "run_demo", "ensure_gains", "HIL_CONTROLLERS",
           "QUICK", "FULL", "write_report"]

#: The controllers driven over the bus.
HIL_CONTROLLERS = ("ftc-fixed", "pid", "smc")
#: Run lengths: HIL duration [s] (None: the scenario's, 120 s for E3) and test-bench scans.
FULL = {"duration": None, "testbench_cycles": 2000}
QUICK = {"duration": 40.0, "testbench_cycles": 300}
#: Status words of a check.
PASS, FAIL, NOT_MET, SKIPPED = "pass", "FAIL", "not met", "skipped"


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


# ------------------------------------------------------------------------------ the steps
def ensure_gains(params, path: Path):
    """``(GainSet, action)``: the gain file at ``path`` for ``params``, synthesised and written
    only when it is missing or stale. Corrupt files and infeasible LMIs raise (``tmv-ftc demo``
    checks the file before it starts: ``check_gain_file``)."""
    try:
        return load_gains(path, params), "fresh: kept as it is"
    except GainFileMissingError:
        action = "missing: synthesised"
    except GainFileStaleError:
        action = "stale: re-synthesised"
    gs = synthesize(params)
    gs.save(path)
    return load_gains(path, params), action


def gains_path_for(params, out: Path) -> Path:
    """The gain file the demo uses: the committed one for the defaults, ``out/gains.json``
    for any other parameter set."""
    return DEFAULT_GAINS_FILE if params_hash(params) == params_hash(DEFAULT) else \
        Path(out) / "gains.json"


def check_gain_file(params, out: Path) -> None:
    """Bad input before any work: a gain file that exists but is corrupt raises
    ``GainFileCorruptError`` with a hint (a missing or stale file is synthesised)."""
    path = gains_path_for(params, out)
    try:
        load_gains(path, params)
    except (GainFileMissingError, GainFileStaleError):
        pass
    except GainFileCorruptError as exc:
        hint = ("restore it with `git checkout firmware_model/data/gains.json` or rewrite it "
                "with `tmv-ftc synthesize --write`" if path == DEFAULT_GAINS_FILE else
                f"delete {str(path)!r} and the demo synthesises a new one")
        raise GainFileCorruptError(f"{exc}; {hint}") from None


def make_hil_controller(name: str, params, gainset=None):
    """A registry controller; ``ftc-fixed`` with an explicit gain set when one is given
    (another vehicle's gain file): ``make_fixed_controller(..., gainset=...)``."""
    if name == "ftc-fixed" and gainset is not None:
        return make_fixed_controller("ftc", params, gainset=gainset)
    return make_controller(name, params)


def hil_job(controller: str, scenario: str, params, gains_path: str | None,
            duration: float | None, seed: int) -> dict:
    """One lockstep HIL run over the virtual bus (runs in a worker process)."""
    t0 = time.perf_counter()

    gs = load_gains(gains_path, params) if gains_path and controller == "ftc-fixed" else None
    ctrl = make_hil_controller(controller, params, gs)
    res = run_hil(resolve_scenario(scenario), ctrl, seed=seed, params=params, duration=duration,
                  config=HilConfig(interface="virtual", mode="lockstep"))
    summary = res.summary()
    summary["gain_source"] = getattr(ctrl, "gain_source", "defaults")
    summary["gains_hash"] = getattr(ctrl, "gains_hash", None)
    summary.update(estimate_summary(res.run, ctrl))
    est = res.run.trace.estimates or {}
    if "eta_hat_0" in est:
        t = res.run.trace.t
        lo = 60.0 if t[-1] > 60.0 else 0.5 * float(t[-1])
        m = t >= lo
        summary["eta_hat_mean"] = [float(est["eta_hat_0"][m].mean()),
                                   float(est["eta_hat_1"][m].mean())]
        summary["eta_hat_window_s"] = [lo, float(t[-1])]   # the report's column says it
    summary["job_wall_time_s"] = time.perf_counter() - t0
    return {"summary": summary, "run": res.run, "events": [list(e) for e in res.events]}


def _record_rows(params, gainset, scenario: str, cycles: int, seed: int):
    """The process-image inputs of the first ``cycles`` scans of the closed-loop ftc-fixed
    run (as ``hil.sim.vectors.closed_loop_input_rows``, with an explicit gain set)."""
    ctrl = make_hil_controller("ftc-fixed", params, gainset)
    return ctrl.program, record_input_rows(ctrl, cycles, scenario, seed, params)


def generate_code(params, gainset, out, scenario: str, cycles: int, seed: int) -> dict:
    """iec, scl (with the replay test bench) and plcopen into ``out/st/<dialect>/`` (``out``
    a ``hil.report.outputs.OutputDir``, or a path: a new one); returns the texts, the manifests and
    the structural check results."""
    if not isinstance(out, OutputDir):
        out = OutputDir(out, written_by="tmv-ftc demo")
    prog, rows = _record_rows(params, gainset, scenario, cycles, seed)
    vectors = record_vectors(prog, rows, "fixed")
    texts, manifests, problems = {}, {}, {}
    for dialect in DIALECTS:
        files = emit(prog, dialect, "fixed", None if dialect == "plcopen" else vectors)
        manifest = {"dialect": dialect, "controller": "ftc", "target": "s7-1200",
                    "profile": "fixed point", "gain_hash": prog.gains_hash,
                    "generator_version": generator_version(),
                    "testbench_cycles": 0 if dialect == "plcopen" else len(vectors),
                    "testbench_scenario": scenario, "files": sorted([*files, "manifest.json"])}
        files["manifest.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
        out.write_files(f"st/{dialect}", files)
        texts[dialect], manifests[dialect] = files, manifest
        if dialect == "iec":
            problems[dialect] = check_iec(files[f"{prog.name}.st"])
        elif dialect == "scl":
            main = files[f"{prog.name}.scl"]
            tb = next(v for k, v in files.items() if k.startswith("TB_"))
            problems[dialect] = check_scl(main) + check_scl(
                tb, external=tuple(n for _, n in scl_block_names(main)))
        else:
            try:
                problems[dialect] = validate_plcopen(files[f"{prog.name}.xml"])
            except ImportError:
                problems[dialect] = None  # lxml is a test dependency
    return {"program": prog, "vectors": vectors, "texts": texts, "manifests": manifests,
            "problems": problems}


def verify_iec(text: str, tb_name: str, cycles: int) -> dict:
    """Parse the iec text with blark, interpret it and run its test bench to the end."""
    t0 = time.perf_counter()
    st = StProgram(text)
    t1 = time.perf_counter()
    inst = st.new(tb_name)
    for _ in range(cycles):
        st.run(tb_name, inst)
    t2 = time.perf_counter()
    return {"cycles": cycles, "cycles_run": int(st.get(inst, "CyclesRun")),
            "done": bool(st.get(inst, "Done")), "mismatches": int(st.get(inst, "Mismatches")),
            "first_mismatch": int(st.get(inst, "FirstMismatch")),
            "parse_s": round(t1 - t0, 2), "replay_s": round(t2 - t1, 2)}


def budget_of(prog, real_prog=None) -> dict:
    """``tmv-ftc budget --target s7-1200 --json`` of the program; with ``real_prog`` (the
    same controller built for the REAL profile) also the share that one takes
    (``real_share_of_period``), the alternative the CPU offers."""
    cost = program_cost(prog, S7_1200, None)
    out = cost.to_json()
    out["target_name"] = S7_1200.name
    if real_prog is not None:
        out["real_share_of_period"] = round(program_cost(real_prog, S7_1200_REAL).share, 5)
    return out


# ------------------------------------------------------------------------------ the run
def _progress():
    from rich.console import Console
    from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                    TextColumn("{task.fields[note]}"), TimeElapsedColumn(),
                    console=Console(stderr=True), transient=False)


def run_demo(cfg: DemoConfig, show_progress: bool = True,
             log: Callable[[str], None] | None = None) -> DemoResult:
    """Run every step; never raises for a failing step (it becomes a failed check)."""
    t_start = time.perf_counter()
    res = DemoResult(cfg)
    out = Path(cfg.out)
    out_dir = OutputDir(out, written_by="tmv-ftc demo", force=cfg.force)
    lengths = QUICK if cfg.quick else FULL
    duration = cfg.duration if cfg.duration is not None else lengths["duration"]
    cycles = cfg.testbench_cycles or lengths["testbench_cycles"]
    if cfg.params_file:
        params = load_params(cfg.params_file)
    else:
        params = DEFAULT
    gains_path = gains_path_for(params, out)
    if gains_path.parent == out:
        out_dir.path(gains_path.name)  # claimed before it is written
    scenario = resolve_scenario(cfg.scenario)
    if duration is not None:
        duration = min(duration, scenario.duration)
    res.info = {"version": version(), "scenario": scenario.name,
                "scenario_description": scenario.description,
                "paper_result": scenario.paper_result, "seed": cfg.seed,
                "params_file": cfg.params_file, "params_hash": params_hash(params),
                "hil_duration_s": duration if duration is not None else scenario.duration,
                "testbench_cycles": cycles, "mode": "quick" if cfg.quick else "full",
                "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                "vehicle": {k: getattr(params.vehicle, k) for k in ("M", "I", "B", "tau_max")}}

    progress = _progress() if show_progress else None
    tasks = {}

    def task(key, description):
        if progress is not None:
            tasks[key] = progress.add_task(description, total=1, note="")

    def done(key, note):
        if progress is not None:
            progress.update(tasks[key], completed=1, note=note)

    checks = {name: Check(name) for name in ("synthesis", "codegen", "ST verification",
                                             "S7-1200 budget", "HIL", "report")}
    checks["S7-1200 budget"].required = False
    res.checks = list(checks.values())
    if progress is not None:
        progress.start()
    pool = None
    try:
        for key, desc in (("gains", "gain file"), ("codegen", "generate iec/scl/plcopen"),
                          ("verify", f"verify iec (blark replay, {cycles} scans)"),
                          ("budget", "S7-1200 budget")):
            task(key, desc)
        for name in cfg.controllers:
            task(f"hil:{name}", f"HIL {scenario.name} {name} (lockstep, virtual)")
        task("report", "report")

        # 1. gains
        c = checks["synthesis"]
        t0 = time.perf_counter()
        gainset = None
        try:
            gainset, action = ensure_gains(params, gains_path)
            c.status, c.detail = PASS, f"{action} ({gains_path.name}, gain hash " \
                f"{gainset.gains_hash})"
            res.gains = {"path": str(gains_path), "action": action,
                         "gains_hash": gainset.gains_hash, "params_hash": gainset.params_hash}
        except Exception as exc:  # noqa: BLE001 - reported as the failed check
            c.status, c.detail = FAIL, f"{type(exc).__name__}: {exc}"
        c.seconds = time.perf_counter() - t0
        done("gains", c.status if c.status != PASS else res.gains["action"])

        # 2. HIL jobs start in the workers while codegen runs here
        futures = {}
        if gainset is not None:
            ctx = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(max_workers=max(1, min(cfg.workers,
                                                              len(cfg.controllers))),
                                       mp_context=ctx)
            t_hil = time.perf_counter()
            for name in cfg.controllers:
                futures[name] = pool.submit(hil_job, name, cfg.scenario, params,
                                            str(gains_path), duration, cfg.seed)
        # 3. codegen and structural checks
        gen = None
        c = checks["codegen"]
        t0 = time.perf_counter()
        if gainset is None:
            c.detail = "no gain set"
            c.status = FAIL
        else:
            try:
                gen = generate_code(params, gainset, out_dir, cfg.scenario, cycles, cfg.seed)
                bad = {d: p for d, p in gen["problems"].items() if p}
                skipped = [d for d, p in gen["problems"].items() if p is None]
                n_files = sum(len(f) for f in gen["texts"].values())
                c.status = FAIL if bad else PASS
                c.detail = (f"{n_files} files in st/iec, st/scl, st/plcopen; structural checks "
                            + ("; ".join(f"{d}: {p[0]}" for d, p in bad.items()) if bad
                               else "clean") +
                            (f" (schema check skipped: lxml not installed for {skipped})"
                             if skipped else ""))
                res.codegen = {"files": {d: sorted(f) for d, f in gen["texts"].items()},
                               "manifests": gen["manifests"], "problems": gen["problems"],
                               "gain_hash": gen["program"].gains_hash,
                               "header_line": next(ln.strip() for ln in gen["texts"]["iec"][
                                   "ftc.st"].splitlines() if "Generator:" in ln)}
            except Exception as exc:  # noqa: BLE001
                c.status, c.detail = FAIL, f"{type(exc).__name__}: {exc}"
        c.seconds = time.perf_counter() - t0
        done("codegen", c.status)

        # 4. ST verification
        c = checks["ST verification"]
        t0 = time.perf_counter()
        if gen is None:
            c.status, c.detail = FAIL, "no generated code"
        else:
            try:
                prog = gen["program"]
                v = verify_iec(gen["texts"]["iec"][f"{prog.name}.st"], f"TB_{prog.name}",
                               len(gen["vectors"]))
                res.verification = v
                ok = v["done"] and v["cycles_run"] == v["cycles"] and v["mismatches"] == 0
                c.status = PASS if ok else FAIL
                c.detail = (f"{v['cycles_run']} of {v['cycles']} scans replayed, "
                            f"{v['mismatches']} mismatches"
                            + ("" if v["mismatches"] == 0 else
                               f" (first at scan {v['first_mismatch']})"))
            except ImportError as exc:
                c.status, c.detail = FAIL, f"blark is not installed ({exc}); install with " \
                    "pip install -e '.[test]'"
            except Exception as exc:  # noqa: BLE001
                c.status, c.detail = FAIL, f"{type(exc).__name__}: {exc}"
        c.seconds = time.perf_counter() - t0
        done("verify", c.status)

        # 5. budget (reported: DINT cannot meet 50 % with this controller, docs/firmware.md)
        c = checks["S7-1200 budget"]
        t0 = time.perf_counter()
        if gen is not None:
            try:
                real_prog = ftc_program.build(params, program_gains("ftc"), S7_1200_REAL,
                                              gainset=gainset)
                b = budget_of(gen["program"], real_prog)
                res.budget = b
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
            except Exception as exc:  # noqa: BLE001
                c.status, c.detail = FAIL, f"{type(exc).__name__}: {exc}"
        c.seconds = time.perf_counter() - t0
        done("budget", c.status)

        # 6. HIL results
        c = checks["HIL"]
        errors = []
        for name, fut in futures.items():
            try:
                r = fut.result()
                res.runs[name] = r["run"]
                res.hil[name] = {**r["summary"], "events": r["events"]}
                s = r["summary"]
                done(f"hil:{name}", f"max e_p {s['max_pos_err_ss_m']:.3f} m, "
                     f"{s['frames_sent']} frames")
            except Exception as exc:  # noqa: BLE001
                errors.append(f"{name}: {type(exc).__name__}: {exc}")
                res.hil[name] = {"error": "".join(traceback.format_exception_only(exc)).strip()}
                done(f"hil:{name}", "crashed")
        if futures:
            c.seconds = time.perf_counter() - t_hil
            bad_metric = [n for n, s in res.hil.items() if "error" not in s and
                          not math.isfinite(s.get("max_pos_err_ss_m", math.nan))]
            if errors or bad_metric:
                c.status = FAIL
                c.detail = "; ".join(errors + [f"{n}: non-finite error" for n in bad_metric])
            else:
                c.status = PASS
                c.detail = f"{len(futures)} runs completed ({', '.join(futures)}), " \
                    f"{res.info['hil_duration_s']:g} s each"
        else:
            c.status, c.detail = FAIL, "not run (no gain set)"

        # 7. report
        c = checks["report"]
        t0 = time.perf_counter()
        res.wall_time_s = time.perf_counter() - t_start
        for rel in ("report.md", "report.html", "report.json", "figures/tracking.png",
                    "figures/eta_hat.png", "figures/budget.png"):
            out_dir.path(rel)  # claimed before they are written (finish drops the unwritten)
        try:
            res.files = write_report(res, out, params)
            c.status, c.detail = PASS, ", ".join(str(Path(p).relative_to(out))
                                                 for p in res.files.values()
                                                 if str(p).endswith((".md", ".html")))
        except Exception as exc:  # noqa: BLE001
            c.status, c.detail = FAIL, f"{type(exc).__name__}: {exc}"
        c.seconds = time.perf_counter() - t0
        res.wall_time_s = time.perf_counter() - t_start
        if c.status == PASS:  # the JSON and the tables carry the final time and status
            try:
                res.files = write_report(res, out, params, figures=False)
            except Exception as exc:  # noqa: BLE001
                c.status, c.detail = FAIL, f"{type(exc).__name__}: {exc}"
        done("report", c.status)
        out_dir.current = {r for r in out_dir.current if (out / r).is_file()}
        for p in res.files.values():  # whatever else the report wrote is the demo's too
            if Path(p).is_file() and Path(p).resolve().is_relative_to(out.resolve()):
                out_dir.path(Path(p).resolve().relative_to(out.resolve()).as_posix())
        out_dir.finish()
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if progress is not None:
            progress.stop()
    res.wall_time_s = time.perf_counter() - t_start
    return res


# ------------------------------------------------------------------------------ the report
def _eta_figure(run, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = run.trace
    est = tr.estimates
    fig, ax = plt.subplots(figsize=(10, 3.8))
    for j, (side, col) in enumerate((("left", "tab:blue"), ("right", "tab:red"))):
        ax.plot(tr.t, tr.eta[:, j], "--", color=col, lw=1, label=f"η {side} (plant)")
        if f"eta_hat_{j}" in est:
            ax.plot(tr.t, est[f"eta_hat_{j}"], color=col, lw=0.9, label=f"η̂ {side} (PLC)")
    lo = 60.0 if tr.t[-1] > 60.0 else 0.5 * float(tr.t[-1])   # as hil_job's eta_hat_mean
    ax.axvspan(lo, float(tr.t[-1]), color="grey", alpha=0.12, lw=0,
               label=f"η̂ mean window {lo:g}-{float(tr.t[-1]):g} s")
    ax.set(xlabel="t [s]", ylabel="efficiency [-]", ylim=(0, 1.15),
           title=f"{run.scenario}: actuator efficiency estimated by {run.controller} over CAN, "
                 f"seed {run.seed}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=5, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _budget_figure(budget: dict, path: Path) -> Path:
    """The program's scan time as one stacked bar, a segment per block, against the limit
    for the whole program (the limit applies to the total, not to a block); the REAL profile
    build's total below it when known."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # a multi-rate program: the worst scan of its frame, the blocks that run on it
    # (docs/firmware.md, "The multi-rate program": share_of_period is that scan's share)
    worst = (budget.get("worst_tick") or {}).get("tick", 0)
    blocks = [b for b in budget["blocks"]
              if worst % b.get("period_scans", 1) == b.get("phase", 0)]
    limit = 100 * budget["max_share"]
    total = 100 * budget["share_of_period"]
    real = budget.get("real_share_of_period")
    fig, ax = plt.subplots(figsize=(10, 3.2 + 0.12 * len(blocks)))
    bar = f"{budget.get('target_name', 'S7-1200')} (DINT)"
    left = 0.0
    cmap = plt.get_cmap("tab20")
    for i, blk in enumerate(blocks):
        w = 100 * blk["share_of_period"]
        ax.barh([bar], [w], left=left, color=cmap(i % 20), edgecolor="white", lw=0.6,
                label=f"{blk['name']}: {w:.1f} %")
        if w >= 4.0:
            ax.text(left + w / 2, 0, blk["name"], ha="center", va="center", fontsize=7,
                    rotation=90 if w < 9 else 0)
        left += w
    ax.text(max(left, limit) + 0.8, 0, f"total {total:.1f} %", va="center", fontsize=9,
            fontweight="bold")
    if real is not None:
        ax.barh(["REAL profile build"], [100 * real], color="tab:grey", label=None)
        ax.text(max(100 * real, limit) + 0.8, 1, f"total {100 * real:.1f} %", va="center",
                fontsize=9, fontweight="bold")
    ax.axvline(limit, color="k", ls="--", lw=1.2)
    ax.text(limit, 1.0, f"limit {limit:.0f} %", va="bottom", ha="center", fontsize=8,
            transform=ax.get_xaxis_transform())
    ax.set_xlim(0, max(100.0, 1.08 * max(left, 100 * (real or 0))))
    ax.invert_yaxis()
    ax.set(xlabel=f"share of the {budget['period_ms']:g} ms scan period [%]")
    ax.set_title(f"S7-1200 scan time of the program: {total:.1f} % of {budget['period_ms']:g} ms "
                 f"({'within' if total <= limit else 'over'} the {limit:.0f} % limit); "
                 + (f"worst scan {worst} of the {budget['hyperperiod_scans']}-scan frame, "
                    if budget.get("hyperperiod_scans", 1) > 1 else "")
                 + "one segment per block", fontsize=10, pad=18)
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False,
              ncol=1 if len(blocks) <= 12 else 2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _num(v, spec=".3f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec) if math.isfinite(v) else str(v)
    return str(v)


def report_tables(res: DemoResult) -> dict[str, tuple[list[str], list[list[str]]]]:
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
                     "schema check skipped (no lxml)" if probs is None else
                     ("clean" if not probs else f"{len(probs)} problems: {probs[0]}")])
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


def write_report(res: DemoResult, out: Path, params, figures: bool = True) -> dict:
    """report.md, report.html (figures embedded), report.json and figures/*.png."""
    out = Path(out)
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
    if figures:
        if "tracking" in figs:
            plot_tracking(runs, figs["tracking"],
                          title=f"HIL {res.info['scenario']} over the virtual CAN bus (lockstep)")
        if "eta_hat" in figs:
            _eta_figure(res.runs["ftc-fixed"], figs["eta_hat"])
        if "budget" in figs:
            _budget_figure(res.budget, figs["budget"])
    tables = report_tables(res)
    info = res.info
    verdict = ("all checks of the demo passed" if res.ok else
               f"FAILED: {', '.join(res.failed)}")
    budget_note = ""
    if res.budget and not res.budget["within_budget"]:
        real = res.budget.get("real_share_of_period")
        budget_note = (f"**S7-1200 budget: not met in DINT.** The fixed-point program takes "
                       f"{100 * res.budget['share_of_period']:.1f} % of the "
                       f"{res.budget['period_ms']:g} ms scan against the "
                       f"{100 * res.budget['max_share']:.0f} % limit"
                       + (f"; its REAL profile build (`tmv-ftc codegen --target "
                          f"s7-1200-real`) takes {100 * real:.1f} %" if real else "")
                       + ". On the CPU 1214C this controller cannot fit 50 % in DINT: "
                         "`python -m benchmarks.dint_floor` puts the floor at 52 % "
                         "(docs/firmware.md). Reported here, not counted as a failure of the "
                         "demo.")
    captions = {
        "tracking": "(a) trajectories against the reference, (b) position error (log scale, "
                    "0.1 m dotted), (c) heading error, over the CAN bus",
        "eta_hat": "actuator efficiency η̂ estimated by the PLC program against the plant's "
                   "true η",
        "budget": "S7-1200 scan time of the program (data-sheet instruction times): the "
                  "blocks stacked into the total, against the limit for the whole program",
    }
    sections = [
        ("Summary", f"**{verdict}** (total {res.wall_time_s:.1f} s, {info['mode']} mode)",
         "summary"),
        ("Gain file", f"`{res.gains.get('path', '-')}`: {res.gains.get('action', '-')}; gain "
                      f"hash `{res.gains.get('gains_hash', '-')}`, parameter hash "
                      f"`{info['params_hash']}`.", None),
        ("Generated Structured Text", "In `st/<dialect>/`; every header carries "
                                      f"`{res.codegen.get('header_line', '-')}`.", "codegen"),
        ("Verification of the iec code", "blark parses the generated iec text; the "
         "IEC-semantics interpreter runs the replay test bench, which compares every output and "
         "OVERFLOW with the Python executor, scan by scan.", "verification"),
        ("S7-1200 budget", budget_note or ("Within the budget." if res.budget else
                                           "Not measured: the budget check did not run "
                                           "(see the summary)."), "budget"),
        (f"HIL: {info['scenario']} in lockstep over the virtual bus",
         f"{info['scenario_description'].rstrip('.')}. Seed {info['seed']}, "
         f"{info['hil_duration_s']:g} s simulated. "
         + (f"The paper reports: {info['paper_result'].rstrip('.')}." if info["paper_result"]
            else "The paper reports no result for this scenario.")
         + " Heading errors in degrees; η̂ is the mean over the window its column names.",
         "hil"),
        ("Bus statistics", "Frames counted at the nodes; E2E errors and malformed frames as "
                           "the receivers classified them (docs/hil.md).", "bus"),
    ]
    fig_after = {"S7-1200 budget": ["budget"],
                 f"HIL: {info['scenario']} in lockstep over the virtual bus":
                     ["tracking", "eta_hat"]}
    head = (f"tmv-ftc {info['version']}, {info['date']}; scenario {info['scenario']}, "
            f"vehicle M = {info['vehicle']['M']:g} kg, B = {info['vehicle']['B']:g} m, "
            f"τ_max = {info['vehicle']['tau_max']:g} N m"
            + (f" (parameters from `{info['params_file']}`)" if info["params_file"] else
               " (embedded defaults)"))
    md = ["# tmv-ftc demo report", "", head, ""]
    body = [f"<h1>tmv-ftc demo report</h1><p>{html.escape(head)}</p>"]
    for title, text, tkey in sections:
        md += [f"## {title}", "", text, ""]
        body.append(f"<h2>{html.escape(title)}</h2>")
        body.append(f"<p class='{'verdict' if title == 'Summary' else ''}'>"
                    f"{_inline_md(text)}</p>")
        if tkey:
            hd, rows = tables[tkey]
            md += [_md_table(hd, rows), ""]
            body.append(_html_table(hd, rows))
        for fk in fig_after.get(title, []):
            if fk in figs and figs[fk].exists():
                rel = figs[fk].relative_to(out).as_posix()
                md += [f"![{captions[fk]}]({rel})", "", f"*{captions[fk]}*", ""]
                data = base64.b64encode(figs[fk].read_bytes()).decode("ascii")
                body.append(f"<figure><img alt='{html.escape(fk)}' "
                            f"src='data:image/png;base64,{data}'><figcaption>"
                            f"{html.escape(captions[fk])}</figcaption></figure>")
    md += ["Produced by `tmv-ftc demo" + (" --quick" if res.config.quick else "") + "`.", ""]
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>tmv-ftc demo "
            f"report</title><style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n")
    files = {"markdown": out / "report.md", "html": out / "report.html",
             "json": out / "report.json"}
    files["markdown"].write_text("\n".join(md), encoding="utf-8")
    files["html"].write_text(page, encoding="utf-8")
    files["json"].write_text(json.dumps(res.to_json(), indent=2, default=_json_default) + "\n",
                             encoding="utf-8")
    for k, p in figs.items():
        files[f"figure:{k}"] = p
    return {k: str(v) for k, v in files.items()}


def _json_default(o):
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    return repr(o)


def _inline_md(text: str) -> str:
    """`code` and **bold** of the section texts, HTML-escaped."""
    import re

    s = html.escape(text)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))
