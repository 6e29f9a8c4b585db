"""The plants a scenario can run against, by name (``--plant``; docs/model.md).

* ``paper``: the paper's model (MODEL.md §2, ``hil.sim.plant``), the design model the LPV
  model, the observers and the gains come from;
* ``truth``: the truth plant (``hil.sim.truth``): turning resistance, traction saturation,
  static friction, motor envelope and lag, drivetrain inertia, ground variation.

Each has a scalar form (one scenario) and a batched form (B scenarios in lockstep) with the same
interface: ``x`` (the 8-state), ``step_command(tau_L, tau_R, eta_L, eta_R, n)``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from firmware_model.errors import UserError
from firmware_model.params import Params
from hil.sim.plant import BatchedPlant, Plant
from hil.sim.truth import TRUTH, BatchedTruthPlant, TruthParams, TruthPlant

__all__ = ["PLANTS", "DEFAULT_PLANT", "make_plant", "make_batched_plant", "check_plant",
           "truth_of"]

#: name -> (scalar class, batched class)
PLANTS = {"paper": (Plant, BatchedPlant), "truth": (TruthPlant, BatchedTruthPlant)}
#: the plant the HIL, the demo and campaigns use unless told otherwise (issue 19)
DEFAULT_PLANT = "truth"


def check_plant(kind: str) -> str:
    if kind not in PLANTS:
        raise UserError(f"unknown plant {kind!r}; choose one of {', '.join(PLANTS)}")
    return kind


def make_plant(kind: str, params: Params, x0, truth: TruthParams = TRUTH):
    """One scenario's plant of ``kind`` from the initial state ``x0`` (6 or 8 values)."""
    cls = PLANTS[check_plant(kind)][0]
    return cls(params, tuple(x0), truth) if kind == "truth" else cls(params, tuple(x0))


def make_batched_plant(kind: str, params: Params, x0: np.ndarray, truth: TruthParams = TRUTH):
    """B scenarios' plants of ``kind`` from the initial states ``x0`` (B, 8)."""
    cls = PLANTS[check_plant(kind)][1]
    return cls(params, x0, truth) if kind == "truth" else cls(params, x0)


def truth_of(scenario, truth: TruthParams = TRUTH) -> TruthParams:
    """The truth plant's parameters for ``scenario``: ``truth`` with the scenario's ground
    (``Scenario.ground``, a file's ``ground`` table); ``truth`` itself when it has none."""
    ground = getattr(scenario, "ground", None)
    if ground is None or ground == truth.ground or not (ground.patches or ground.slope_x):
        return truth
    return replace(truth, ground=ground)
