"""Batched execution: many fixed-point controllers and plants in lockstep over numpy arrays.

* :class:`BatchedProgram`: the numpy back end of the fixed-point IR
  (``firmware_model.fixed.backends.numpy``, re-exported here): the program's schedule over
  ``int64`` arrays with a batch dimension, bit-identical to the executor
  (``tests/test_batch.py``).
* :func:`run_batch`: the closed loop of ``hil.sim.runner.run`` for B scenarios at once, each
  part in its batched shape beside the scalar one, the same bits: the plant
  (``hil.sim.plant.BatchedPlant``), the sensors and faults (``hil.sim.sensors.BatchedSensors``,
  ``hil.sim.faults``, each scenario with its own random streams), the references
  (``hil.sim.trajectories.BatchedReference``), the input stage
  (``firmware_model.programs.process_image.BatchedInputStage``), one batched controller scan
  per period, and the metrics of ``hil.sim.metrics.error_metrics``.
"""

from __future__ import annotations

import numpy as np

from firmware_model.controllers import make_controller
from firmware_model.fixed.backends.numpy import BatchedProgram
from firmware_model.params import DEFAULT, Params
from firmware_model.programs.controller import site_label
from firmware_model.programs.process_image import BatchedInputStage
from hil.sim.faults import batched_eta
from hil.sim.metrics import error_metrics, heading_error_of, position_error_xy, steady_window
from hil.sim.plant import BatchedPlant  # noqa: F401 - re-exported (tests, old callers)
from hil.sim.plants import make_batched_plant, truth_of
from hil.sim.sensors import BatchedSensors
from hil.sim.trajectories import BatchedReference

__all__ = ["BatchedProgram", "BatchedFixedController", "run_batch", "BatchResult"]


class BatchedFixedController:
    """B fixed-point controllers of one program (``<name>-fixed``) in lockstep, with the
    input stage (float to raw process image) of ``FixedPointController`` vectorised
    (``firmware_model.programs.process_image.BatchedInputStage``)."""

    def __init__(self, name: str, size: int, params: Params = DEFAULT):
        base = name.removesuffix("-fixed")
        self.template = make_controller(f"{base}-fixed", params)
        self.name = f"{base}-fixed"
        self.params = params
        self.program = self.template.program
        self.exe = BatchedProgram(self.program, size)
        self.stage = BatchedInputStage(self.template.counts_to_speed(1), size)
        self._fr = [2.0 ** -n.type.frac for _, n, _ in self.program.outputs]
        self._outputs = {nm: j for j, (nm, _, _) in enumerate(self.program.outputs)}

    def reset(self) -> None:
        self.exe.reset()
        self.stage.reset()

    def step(self, values, valid, ref_x, ref_y) -> np.ndarray:
        """Measurements (5, B) with their validity (5, B) and the reference points (B,), as
        ``hil.sim.sensors.BatchedSensors`` gives them -> torques (B, 2)."""
        O = self.exe.step(self.stage.image(values, valid, ref_x, ref_y))
        return np.stack([O[0] * self._fr[0], O[1] * self._fr[1]], axis=1)

    def output(self, name: str) -> np.ndarray:
        j = self._outputs[name]
        return self.exe.O[j] * self._fr[j]

    def saturated(self) -> np.ndarray:
        return self.exe.F.any(axis=0)

    def saturations(self) -> list[list[str]]:
        """Per instance, the names of the latched sites (``FixedPointController.saturations``)."""
        F = self.exe.F
        return [[site_label(n) for n in self.program.sites if F[n.site, j]]
                for j in range(self.exe.size)]


class BatchResult:
    """What ``run_batch`` returns: the time grid, the errors (N, B), the traces if recorded,
    per scenario the metrics, whether a saturation bit latched and the sites' names (as
    ``FixedPointController.saturations``)."""

    def __init__(self, t, state, tau_cmd, e, eh, metrics, saturated, saturations):
        self.t, self.state, self.tau_cmd, self.e, self.eh = t, state, tau_cmd, e, eh
        self.metrics = metrics
        self.saturated = saturated
        self.saturations = saturations


def run_batch(scenarios, controller: str, seeds, params: Params = DEFAULT,
              duration: float | None = None, record: bool = False,
              observer=None, plant: str = "paper") -> BatchResult:
    """``hil.sim.runner.run`` for every scenario at once (a fixed-point controller). With
    ``record``: the full state and torque traces (N, B, .); always the position and heading
    errors (N, B) and each scenario's metrics (as ``hil.sim.metrics.tracking_metrics``).
    ``observer(k, ctrl, u, x)``, if given, is called after each scan with the step index, the
    :class:`BatchedFixedController` (its outputs), the torque commands (B, 2) and the plant
    state of that scan (B, 8): reductions over a long run without recording the traces.
    ``plant``: ``hil.sim.plants`` ("paper", the design model, as ``runner.run``; or "truth",
    whose ground is the first scenario's: a batch shares one ground)."""
    scenarios = list(scenarios)
    B = len(scenarios)
    T = params.timing.controller_period
    n_sub = params.timing.substeps
    dur = [s.duration if duration is None else duration for s in scenarios]
    if len(set(dur)) != 1:
        raise ValueError("a batch runs scenarios of one duration")
    N = int(round(dur[0] / T)) + 1
    ctrl = BatchedFixedController(controller, B, params)
    ctrl.reset()
    faults = [s.faults_for(ctrl.name) for s in scenarios]
    sensors = BatchedSensors(params, faults, [s.channel_scales(params) for s in scenarios],
                             seeds, N)
    refs = BatchedReference([s.trajectory for s in scenarios], N, T)
    eta = batched_eta(faults, N, T)
    x0 = np.array([(*s.initial_pose, 0.0, 0.0, 0.0, 0.0, 0.0) for s in scenarios], dtype=float)
    plant = make_batched_plant(plant, params, x0, truth_of(scenarios[0]))
    e = np.empty((N, B))
    eh = np.empty((N, B))
    state = np.empty((N, B, 8)) if record else None
    tau = np.empty((N, B, 2)) if record else None
    with np.errstate(all="ignore"):   # a diverging scenario goes NaN; the others are unharmed
        for k in range(N):
            X = plant.x
            values, valid = sensors.sample(k, X)
            xr, yr, hr = refs.at(k)
            e[k] = position_error_xy(X[0], X[1], xr, yr)
            eh[k] = heading_error_of(X[2], hr)
            u = ctrl.step(values, valid, xr, yr)
            if record or observer is not None:
                rows = np.stack(X, axis=1)
                if record:
                    state[k] = rows
                    tau[k] = u
                if observer is not None:
                    observer(k, ctrl, u, rows)
            plant.step_command(u[:, 0], u[:, 1], eta[k, :, 0], eta[k, :, 1], n_sub)
    t = np.arange(N) * T
    metrics = error_metrics(t, e, eh, [steady_window(s.window, float(t[-1])) for s in scenarios])
    return BatchResult(t, state, tau, e, eh, metrics, ctrl.saturated(), ctrl.saturations())
