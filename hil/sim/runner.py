"""The direct (busless) closed-loop runner: plant + sensors + faults + controller.

Per controller period k (t = k T): sample the sensors on the true state, read the reference
point, step the controller, pass its torques through the actuator model (saturation, then the
scheduled efficiency) and integrate the plant over the period at its fine step. The torque of
period k acts over [t_k, t_k+1): the one-sample delay of a PLC scan.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_model.interface import Controller, Reference
from firmware_model.params import DEFAULT, Params
from hil.sim.metrics import error_metrics, heading_error, position_error, steady_window
from hil.sim.plants import make_plant, truth_of
from hil.sim.scenarios import Scenario
from hil.sim.sensors import SensorSuite

__all__ = ["Trace", "TraceRecorder", "RunResult", "run", "steady_window"]


@dataclass
class Trace:
    """Everything recorded at the controller period (arrays with one row per period)."""

    t: np.ndarray
    state: np.ndarray        # true plant state, 8 columns
    ref: np.ndarray          # reference position (x_r, y_r)
    ref_heading: np.ndarray  # theta_r
    meas: np.ndarray         # x, y, theta, Omega_L, Omega_R as the controller read them
    valid: np.ndarray        # per-channel new-sample flags
    counts: np.ndarray       # encoder pulses per period (l, r)
    tau_cmd: np.ndarray      # controller output
    tau_eff: np.ndarray      # torque reaching the tracks (after limit and eta)
    eta: np.ndarray          # true efficiency (eta_L, eta_R)
    slip: np.ndarray         # true track slip (Theta_L, Theta_R)
    estimates: dict[str, np.ndarray] = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: v for k, v in self.__dict__.items() if k != "estimates"}
        out.update({f"est_{k}": v for k, v in self.estimates.items()})
        return out

    def save(self, path: str | Path) -> None:
        """Write the trace as .npz (all arrays) or .csv (one column per scalar)."""
        path = Path(path)
        arrays = self.arrays()
        if path.suffix == ".csv":
            cols, names = [], []
            for k, v in arrays.items():
                v = np.asarray(v, dtype=float).reshape(len(self.t), -1)
                for j in range(v.shape[1]):
                    names.append(k if v.shape[1] == 1 else f"{k}_{j}")
                    cols.append(v[:, j])
            np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(names),
                       comments="")
        else:
            np.savez_compressed(path, **arrays)


class TraceRecorder:
    """A :class:`Trace` being written, one row per controller period: its arrays preallocated
    for ``N`` periods (``t`` filled in), the controller's estimate rows, and :meth:`trace` at the
    end. The busless runner and the HIL harness (``hil.can.harness``) both record through it."""

    def __init__(self, N: int, T: float, controller: Controller):
        self.t = np.arange(N) * T
        self.state = np.empty((N, 8))
        self.ref = np.empty((N, 2))
        self.ref_heading = np.empty(N)
        self.meas = np.empty((N, 5))
        self.valid = np.empty((N, 5), dtype=bool)
        self.counts = np.empty((N, 2), dtype=np.int64)
        self.tau_cmd = np.empty((N, 2))
        self.tau_eff = np.empty((N, 2))
        self.eta = np.empty((N, 2))
        self.slip = np.empty((N, 2))
        self.est_rows: list[dict] = []
        self.record_est = bool(controller.estimates())

    def trace(self, lenient: bool = False) -> Trace:
        """The trace; ``lenient``: an estimate that does not stack into a float array (a key
        missing from a row, a ragged value) is left out instead of raising."""
        estimates = {}
        if self.est_rows:
            for key in self.est_rows[0]:
                try:
                    estimates[key] = np.asarray([row[key] for row in self.est_rows],
                                                dtype=float)
                except (KeyError, ValueError, TypeError):
                    if not lenient:
                        raise
        return Trace(self.t, self.state, self.ref, self.ref_heading, self.meas, self.valid,
                     self.counts, self.tau_cmd, self.tau_eff, self.eta, self.slip, estimates)


@dataclass
class RunResult:
    scenario: str
    controller: str
    seed: int
    trace: Trace
    metrics: dict
    wall_time_s: float

    def summary(self) -> dict:
        out = {"scenario": self.scenario, "controller": self.controller, "seed": self.seed}
        out.update(self.metrics)
        out["sim_time_s"] = float(self.trace.t[-1])
        out["wall_time_s"] = self.wall_time_s
        return out


def run(scenario: Scenario, controller: Controller, seed: int = 0,
        params: Params = DEFAULT, duration: float | None = None, progress=None,
        plant: str = "paper") -> RunResult:
    """Close the loop for one scenario against ``plant`` (``hil.sim.plants``: "paper", the
    design model, or "truth"); returns the trace and the MODEL.md §6 metrics."""
    t_wall = time.perf_counter()
    T = params.timing.controller_period
    n_sub = params.timing.substeps
    duration = scenario.duration if duration is None else duration
    N = int(round(duration / T)) + 1
    faults = scenario.faults_for(controller.name)
    plant = make_plant(plant, params, (*scenario.initial_pose, 0.0, 0.0, 0.0),
                       truth_of(scenario))
    sensors = SensorSuite(params, faults, scenario.channel_scales(params), seed)
    traj = scenario.trajectory
    controller.reset()
    k_speed = 1.0 / sensors.counts_per_speed

    rec = TraceRecorder(N, T, controller)

    for k in range(N):
        tk = k * T
        x = plant.x
        rec.state[k] = x
        m = sensors.sample(tk, x)
        xr, yr, dxr, dyr, _, _ = traj.pva(tk)
        rec.ref[k] = (xr, yr)
        rec.ref_heading[k] = math.atan2(dyr, dxr)
        rec.meas[k] = (m.x, m.y, m.theta, m.count_l * k_speed, m.count_r * k_speed)
        rec.valid[k] = m.valid
        rec.counts[k] = (m.count_l, m.count_r)
        u = controller.step(m, Reference(xr, yr))
        rec.tau_cmd[k] = u
        e = faults.eta(tk)
        rec.eta[k] = e
        rec.tau_eff[k] = plant.step_command(u[0], u[1], e[0], e[1], n_sub)
        rec.slip[k] = plant.slip
        if rec.record_est:
            rec.est_rows.append(controller.estimates())
        if progress is not None and k % 500 == 0:
            progress(k, N)

    trace = rec.trace()
    window = steady_window(scenario.window, float(trace.t[-1]))
    metrics = error_metrics(trace.t, position_error(trace.state, trace.ref),
                            heading_error(trace.state, trace.ref_heading), window)
    return RunResult(scenario.name, controller.name, seed, trace, metrics,
                     time.perf_counter() - t_wall)
