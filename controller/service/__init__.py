"""The controller service, composed from parts (each module one job).

The run core, shared by ``ebplan run``, the daemon (``ebplan serve``) and ``ebplan sim``:

- :mod:`.core` — :class:`RunCore`, one object owning one path's run (restart, start check, budget
  changes, the path end, the summary's figures);
- :mod:`.tick` — the allocation-free control tick (budget → correction → planner → command law →
  guard → actuate → meter → trace row);
- :mod:`.laws` — the command laws behind one interface (the velocity law; sim's are in ``sim``);
- :mod:`.budget` — the budget sources behind one interface (model, drive currents, battery);
- :mod:`.guard` — the setpoint guard between the planner and the actuator, and the start check;
- :mod:`.clock` — the loop clock (absolute deadlines, overruns, skip-ahead) and simulated time;
- :mod:`.record` — the run record: directory, trace file, ``summary.json``, ``run.mcap``;
- :mod:`.summary` — the one schema of ``summary.json`` (``docs/summary.schema.json``);
- :mod:`.loop` — the fixed-rate loop of a run on the drives (watchdog, why a run ends);

``ebplan run``, the one-shot around the core:

- :mod:`.motion` — robot model, joint path and planner built from the configuration;
- :mod:`.app` — the composition root (start-up and teardown of one run);
- :mod:`.entry` — from arguments to exit code;
- :mod:`.results` — the run's result, exit code and timing summary;

and the typed boundaries (:mod:`.protocols`: drive set and its factory, telemetry) with the real
drive set (:mod:`.drives`, EPOS2 over CANopen).
"""

from controller.service.app import ConfigRefusedError, ControllerService, ServiceError, StartupError, run_service
from controller.service.budget import BudgetSource, CurrentsBudget, ModelBudget, ReservoirBudget, budget_source
from controller.service.core import RunCore
from controller.service.drives import Epos2Drives
from controller.service.guard import GuardCode, GuardLimits, SetpointGuard, StartVerdict, start_check
from controller.service.motion import Motion, MotionError, build_motion
from controller.service.protocols import DriveSet, DriveSetFactory, Feedback, TelemetrySink
from controller.service.results import ExitCode, RunResult, dumps_strict
from controller.service.tick import ControlTick

__all__ = [
    "BudgetSource",
    "ConfigRefusedError",
    "ControlTick",
    "ControllerService",
    "CurrentsBudget",
    "DriveSet",
    "DriveSetFactory",
    "Epos2Drives",
    "ExitCode",
    "Feedback",
    "GuardCode",
    "GuardLimits",
    "ModelBudget",
    "Motion",
    "MotionError",
    "ReservoirBudget",
    "RunCore",
    "RunResult",
    "ServiceError",
    "SetpointGuard",
    "StartVerdict",
    "StartupError",
    "TelemetrySink",
    "budget_source",
    "build_motion",
    "dumps_strict",
    "run_service",
    "start_check",
]
