"""The pure, allocation-free RHPC-Newton planner (Cunha 2020, chapters 2-4).

No I/O, no clock, no asyncio/can/zenoh: time and measurements are arguments. The numerics live
in one C kernel (``kernel.c``) shared with the native FMU; its ABI is declared in ``layout.py``.
"""

from .correction import ModelCorrection
from .errors import KernelBuildError, PathError, PlannerError, PlannerParameterError
from .lifted import LiftedSystem, system_from_poles, thesis_system
from .optimal import (
    OptimalPlanner,
    PlanResult,
    ShortBudgetError,
    TimingFlags,
    TimingParams,
    TimingStatus,
)
from .paths import (
    FourierPath,
    GeometricPath,
    LinePath,
    SinusoidPath,
    SinusoidTerm,
    SplinePath,
    TabulatedPath,
)
from .planner import (
    DynamicTables,
    KernelBlock,
    Planner,
    PlannerParams,
    Prediction,
    PredictionProbe,
    Setpoint,
    StepFlags,
    StepStatus,
    kernel_sources,
)
from .timing_api import RunPrediction, Timing

#: Either timing's planner (``planner.timing``). Code that needs only the common surface takes a
#: :class:`Timing`; this union remains for the call sites that still tell the two apart.
PathPlanner = Planner | OptimalPlanner

# mypy checks here that both timings satisfy the one surface (a missing or mistyped member of
# either class is a type error on these lines).
_THESIS_TIMING: type[Timing] = Planner
_OPTIMAL_TIMING: type[Timing] = OptimalPlanner

__all__ = [
    "DynamicTables",
    "FourierPath",
    "GeometricPath",
    "KernelBlock",
    "KernelBuildError",
    "LiftedSystem",
    "LinePath",
    "ModelCorrection",
    "OptimalPlanner",
    "PathError",
    "PathPlanner",
    "PlanResult",
    "Planner",
    "PlannerError",
    "PlannerParameterError",
    "PlannerParams",
    "Prediction",
    "PredictionProbe",
    "RunPrediction",
    "Setpoint",
    "ShortBudgetError",
    "SinusoidPath",
    "SinusoidTerm",
    "SplinePath",
    "StepFlags",
    "StepStatus",
    "TabulatedPath",
    "Timing",
    "TimingFlags",
    "TimingParams",
    "TimingStatus",
    "kernel_sources",
    "system_from_poles",
    "thesis_system",
]
