"""The work of each step of ``tmv-ftc demo`` (``hil.report.demo``), without its bookkeeping:
the gain file, the generated code and its structural checks, the verification of the iec
text, the S7-1200 budget and one HIL run. Each function returns plain data or raises; the
demo turns a raise into a failed check.
"""

from __future__ import annotations

import json
import time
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
from firmware_model.programs.registry import make_fixed_controller
from hil.can.harness import HilConfig, run_hil
from hil.report.outputs import OutputDir
from hil.sim.metrics import estimate_summary
from hil.sim.scenarios import resolve_scenario
from hil.sim.vectors import record_input_rows

__all__ = ["ensure_gains", "gains_path_for", "check_gain_file", "make_hil_controller",
           "hil_job", "eta_window", "generate_code", "verify_iec", "budget_of"]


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


def eta_window(t) -> float:
    """The start of the window over which the report averages η̂: 60 s, or half a shorter
    run (the end is the run's end)."""
    return 60.0 if t[-1] > 60.0 else 0.5 * float(t[-1])


def hil_job(controller: str, scenario: str, params, gains_path: str | None,
            duration: float | None, seed: int, plant: str = "paper") -> dict:
    """One lockstep HIL run over the virtual bus (runs in a worker process)."""
    t0 = time.perf_counter()

    gs = load_gains(gains_path, params) if gains_path and controller == "ftc-fixed" else None
    ctrl = make_hil_controller(controller, params, gs)
    res = run_hil(resolve_scenario(scenario), ctrl, seed=seed, params=params, duration=duration,
                  config=HilConfig(interface="virtual", mode="lockstep", plant=plant))
    summary = res.summary()
    summary["gain_source"] = getattr(ctrl, "gain_source", "defaults")
    summary["gains_hash"] = getattr(ctrl, "gains_hash", None)
    summary.update(estimate_summary(res.run, ctrl))
    est = res.run.trace.estimates or {}
    if "eta_hat_0" in est:
        t = res.run.trace.t
        lo = eta_window(t)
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


def _structural_problems(dialect: str, prog, files: dict) -> list:
    """The structural checks of one dialect's files (``codegen.checks``)."""
    if dialect == "iec":
        return check_iec(files[f"{prog.name}.st"])
    if dialect == "scl":
        main = files[f"{prog.name}.scl"]
        tb = next(v for k, v in files.items() if k.startswith("TB_"))
        return check_scl(main) + check_scl(tb, external=tuple(n for _, n in
                                                              scl_block_names(main)))
    return validate_plcopen(files[f"{prog.name}.xml"])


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
        problems[dialect] = _structural_problems(dialect, prog, files)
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
