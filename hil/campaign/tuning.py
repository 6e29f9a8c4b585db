"""The one tuning procedure every controller goes through (docs/experiments.md §8, fairness).

Differential evolution (scipy) over the controller's declared free gains (``Gains.TUNED``:
name -> (low, high)), searched in log space, the same for every controller:

- **one cost, two scenarios**: the fault-free circle without noise (E1) and with the 5 %
  sensor noise (E2), each run once with simulation seed ``SIM_SEED`` = 0, a development seed
  (0-4; seeds 5-14 are held out for the evaluation and never seen by the tuning). The cost of
  a gain set is the sum over E1 and E2 of

      mean_t e_p(t) over the whole run  +  max e_p(t) over the steady window [30, 120] s

  on the true plant state (the first term rewards fast convergence from the 2 m initial
  offset, the second steady accuracy). A run that fails or gives NaN costs 1e3. The runs are on
  the paper plant, the design model the controllers are designed on.
- **one bound rule** (the cascade rule, ``CASCADE_CAPS``): every gain that turns a pose error
  into a velocity or yaw-rate command (``OUTER_LOOP``: the kinematic gains of the Kanayama law
  of ``smc``, ``ekf`` and ``ftc``, the position and heading gains of ``pid``) is capped at the
  same bandwidth, 1 1/s on position, 2 1/s on heading (an integral gain at 0.25 1/s², a
  derivative at 1); the inner loops on the wheel speeds keep their declared ranges;
- **one budget**: ``POPULATION`` = 16 members for every controller (a Latin hypercube drawn
  from the optimiser seed, its first member the controller's defaults), a budget of cost
  evaluations (``DEFAULT_BUDGET`` = 128: 8 generations), optimiser seed 0.

The gains are then frozen and written to ``firmware_model/data/tuned_gains.json`` together
with the command that reproduces them; the fault scenarios E3, E4 are only run afterwards.
``evaluate`` gives the worst and mean steady maximum error of a gain set over a set of seeds
on the paper plant (``tmv-ftc tune --evaluate 5-14``: the held-out check).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from firmware_model.controllers import TUNED_GAINS_FILE, gains_class, make_controller
from firmware_model.params import DEFAULT, Params
from hil.sim.metrics import position_error
from hil.sim.runner import run
from hil.sim.scenarios import get_scenario

__all__ = ["cost", "tune", "save_tuned", "population", "min_budget", "search_space",
           "evaluate", "TUNING_PLANT", "TUNING_SCENARIOS", "SIM_SEED", "DEVELOPMENT_SEEDS",
           "HELD_OUT_SEEDS",
           "POPULATION", "DEFAULT_BUDGET", "CASCADE_CAPS", "OUTER_LOOP"]

#: The plant of the tuning runs: the paper's model, the design model the controllers are
#: designed on (``hil.sim.plants``); never the truth plant (issue 19: no tuning on the truth).
TUNING_PLANT = "paper"
#: The scenarios of the tuning cost: fault-free, without and with the 5 % sensor noise.
TUNING_SCENARIOS = ("E1", "E2")
#: Seeds the tuning may see (and the results table's seeds 0-4); 5-14 are held out.
DEVELOPMENT_SEEDS = range(0, 5)
HELD_OUT_SEEDS = range(5, 15)
#: Simulation seed of the tuning runs (the noise realisation); the tuning ``seed`` drives only
#: the optimiser, so every controller is scored on the very same runs.
SIM_SEED = 0
assert SIM_SEED in DEVELOPMENT_SEEDS
#: Members of the differential-evolution population, the same for every controller.
POPULATION = 16
#: Cost evaluations per controller by default (8 generations of 16).
DEFAULT_BUDGET = 128
FAIL_COST = 1e3

#: The cascade rule: upper bounds of the outer-loop gains by role, the same for every
#: controller. The outer loop acts on the pose (raw or estimated), whose noise at the design
#: level (0.5 m GNSS) an estimator brings down to centimetres only below about 1 1/s of
#: position bandwidth; its command must stay slower than that, and the heading loop at most
#: twice as fast. An integral gain is capped at cap_position**2 / 4 (a PI at the cap keeps
#: real poles), a derivative gain (dimensionless, velocity-error feedback) at 1.
CASCADE_CAPS = {"position": 1.0, "heading": 2.0, "position_integral": 0.25,
                "position_derivative": 1.0}
_KANAYAMA = {"k_x": "position", "k_y": "position", "k_theta": "heading"}
#: Which tuned gains are outer-loop gains, and of which role, per controller.
OUTER_LOOP = {
    "pid": {"kp": "position", "ki": "position_integral", "kd": "position_derivative",
            "k_theta": "heading"},
    "smc": _KANAYAMA,
    "ekf": _KANAYAMA,
    "ftc": _KANAYAMA,
}


def search_space(controller: str) -> dict[str, tuple[float, float]]:
    """The controller's declared ``TUNED`` ranges with the cascade rule applied."""
    space = dict(gains_class(controller).TUNED)
    try:
        roles = OUTER_LOOP[controller]
    except KeyError:
        raise ValueError(f"{controller!r} has no outer-loop roles in tuning.OUTER_LOOP; "
                         f"expected one of {sorted(OUTER_LOOP)!r}") from None
    for name, role in roles.items():
        lo, hi = space[name]
        cap = CASCADE_CAPS[role]
        if lo >= cap:
            raise ValueError(f"{controller}.{name}: lower bound {lo!r} is not below the "
                             f"cascade cap {cap!r} of a {role} gain")
        space[name] = (lo, min(hi, cap))
    return space


def _run_cost(controller: str, gains: dict, scenario: str, params: Params, seed: int,
              duration: float | None, plant: str = TUNING_PLANT) -> float:
    ctrl = make_controller(controller, params, gains=gains, use_tuned=False)
    try:
        res = run(get_scenario(scenario), ctrl, seed=seed, params=params, duration=duration,
                  plant=plant)
    except (ArithmeticError, ValueError):
        return FAIL_COST
    e = position_error(res.trace.state, res.trace.ref)
    j = float(np.mean(e)) + res.metrics["max_pos_err_ss_m"]
    return j if math.isfinite(j) else FAIL_COST


def cost(controller: str, gains: dict, params: Params = DEFAULT, seed: int = SIM_SEED,
         duration: float | None = None, plant: str = TUNING_PLANT) -> float:
    """Tuning cost J of one gain set: the sum over ``TUNING_SCENARIOS`` (module docstring).
    Gains not given take the gains class's defaults (never the committed file's)."""
    if seed not in DEVELOPMENT_SEEDS:
        raise ValueError(f"tuning seed {seed!r}: expected one of the development seeds "
                         f"{list(DEVELOPMENT_SEEDS)!r}; {HELD_OUT_SEEDS.start}-"
                         f"{HELD_OUT_SEEDS.stop - 1} are held out")
    return sum(min(FAIL_COST, _run_cost(controller, gains, sc, params, seed, duration, plant))
               for sc in TUNING_SCENARIOS)


def population(controller: str) -> int:
    """Members of the differential-evolution population (the same for every controller)."""
    gains_class(controller)
    return POPULATION


def min_budget(controller: str) -> int:
    """The smallest budget that searches at all: the initial population and one generation
    (a smaller one only evaluates the start; ``tmv-ftc tune`` refuses it)."""
    return 2 * population(controller)


def tune(controller: str, budget: int = DEFAULT_BUDGET, seed: int = 0,
         params: Params = DEFAULT, duration: float | None = None, progress=None,
         plant: str = TUNING_PLANT, decided: dict | None = None) -> dict:
    """Tune a controller's free gains with a fixed budget of cost evaluations, on ``plant``
    (``TUNING_PLANT``, the design model, unless told otherwise). ``decided``: gains fixed by
    a design decision (name -> value; the gain file's ``decided`` entries), left out of the
    search and held at that value in every evaluation."""
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    gcls = gains_class(controller)
    decided = dict(decided or {})
    space = {n: b for n, b in search_space(controller).items() if n not in decided}
    if not space:
        raise ValueError(f"{controller}: every free gain is decided; nothing to tune")
    names = list(space)
    lo = np.log([space[n][0] for n in names])
    hi = np.log([space[n][1] for n in names])
    defaults = gcls()
    pop = population(controller)
    init = lo + (hi - lo) * qmc.LatinHypercube(d=len(names), seed=seed).random(pop)
    init[0] = np.clip(np.log([getattr(defaults, n) for n in names]), lo, hi)
    maxiter = max(0, budget // pop - 1)
    evals = 0
    best = [math.inf, None]
    t0 = time.perf_counter()

    def f(z):
        nonlocal evals
        evals += 1
        g = {n: float(math.exp(v)) for n, v in zip(names, z)}
        j = cost(controller, {**decided, **g}, params, SIM_SEED, duration, plant)
        if j < best[0]:
            best[0], best[1] = j, g
        if progress is not None:
            progress(evals, budget, best[0])
        return j

    differential_evolution(f, list(zip(lo, hi)), seed=seed, maxiter=maxiter, init=init,
                           polish=False, tol=0.0, atol=0.0, updating="immediate")
    fixed = {**{k: v for k, v in dataclasses.asdict(defaults).items() if k not in space},
             **decided}
    return {"gains": {**fixed, **best[1]}, "cost": best[0], "evaluations": evals,
            "budget": budget, "seed": seed, "population": pop,
            "scenarios": list(TUNING_SCENARIOS), "sim_seed": SIM_SEED, "plant": plant,
            "bounds": {n: list(b) for n, b in space.items()},
            "wall_time_s": round(time.perf_counter() - t0, 1)}


def _one_run(job):
    controller, gains, scenario, seed = job[:4]
    plant = job[4] if len(job) > 4 else TUNING_PLANT
    ctrl = make_controller(controller, gains=gains, use_tuned=gains is None)
    return run(get_scenario(scenario), ctrl, seed=seed,
               plant=plant).metrics["max_pos_err_ss_m"]


def evaluate(controller: str, scenarios, seeds, gains: dict | None = None,
             workers: int = 1, plant: str = TUNING_PLANT) -> dict:
    """Worst and mean over ``seeds`` of the steady max error per scenario, with ``gains``
    (None: the committed tuned gains). -> {scenario: {"worst": m, "mean": m}}."""
    jobs = [(controller, gains, sc, s, plant) for sc in scenarios for s in seeds]
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers) as ex:
            values = list(ex.map(_one_run, jobs))
    else:
        values = [_one_run(j) for j in jobs]
    n = len(seeds)
    return {sc: {"worst": max(values[i * n:(i + 1) * n]),
                 "mean": float(np.mean(values[i * n:(i + 1) * n]))}
            for i, sc in enumerate(scenarios)}


def save_tuned(controller: str, result: dict, command: str,
               path: Path = TUNED_GAINS_FILE) -> None:
    """Merge one controller's tuned gains into ``path`` (the committed file by default:
    ``tmv-ftc tune`` asks for ``--write`` before it changes it); the file is replaced
    atomically (other processes read it while a tuning runs)."""
    path = Path(path)
    data = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    data["procedure"] = __doc__.strip().splitlines()[0]
    data.setdefault("controllers", {})
    data["controllers"][controller] = {**result, "command": command}
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(path)
