"""Where the batched forms of the simulation's I/O live (a re-export, kept for old imports).

Each batched class now stands beside its scalar original, with the arithmetic shared where
numpy allows (docs/architecture.md, "One simulation, two shapes"):

* :class:`BatchedSensors`: ``hil.sim.sensors``, beside ``SensorSuite``; its fault injection is
  ``hil.sim.faults.BatchedFaultInjector``, beside ``SensorFaultInjector``, both reading the
  table of fault kinds ``hil.sim.faults.KINDS``;
* :class:`BatchedInputStage`: ``firmware_model.programs.process_image``, beside ``InputStage``;
* :class:`BatchedReference`: ``hil.sim.trajectories`` (``Trajectory.pva_array``);
* :func:`batched_eta`: ``hil.sim.faults`` (``FaultSchedule.eta_array``);
* ``wrap_angle_np`` is ``firmware_model.interface.wrap_angle``, which works on arrays.
"""

from __future__ import annotations

from firmware_model.interface import wrap_angle as wrap_angle_np
from firmware_model.programs.process_image import BatchedInputStage
from hil.sim.faults import KIND_RANK, batched_eta
from hil.sim.sensors import BatchedSensors
from hil.sim.trajectories import BatchedReference

__all__ = ["BatchedSensors", "BatchedInputStage", "BatchedReference", "batched_eta",
           "wrap_angle_np", "KIND_RANK"]
