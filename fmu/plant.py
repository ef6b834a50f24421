"""A plant FMU for FMU-to-FMU co-simulation: n independent joints (inertia J, damping b) under
computed-torque tracking of the planner's setpoints (``fmu/c/plant_model.c`` beside the FMI
plumbing ``fmu/c/fmi2_common.c``; its variables declared once below, into modelDescription.xml and
the binary's ``fmu_variables.h``).

With J = 1, b = 0 it is the unit-mass double integrator of thesis §3.2, the model the planner's
linearized energy counts: its ``energy`` output, ∫ Σ|q̇ᵢ τᵢ| dt, is what the ``integral``
energy sum predicts when the tracking is perfect.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from .binary import common_sources, guid_of, write_fmu
from .errors import FmuBuildError
from .model_description import model_xml
from .variables import Var, variables_header, vector

SOURCE = Path(__file__).resolve().parent / "c" / "plant_model.c"
#: the plant's vectors: ``q_d[i] = VR_Q_D_BASE + i`` and so on (n <= 16)
PLANT_VECTORS = {"q0": 400, "q_d": 100, "qd_d": 200, "qdd_d": 300, "q": 500, "qd": 600, "tau": 700}


def plant_variables(q0: Sequence[float], unit: str = "rad") -> list[Var]:
    n = len(q0)
    tq = "N.m" if unit == "rad" else "N"
    inertia = "kg.m2" if unit == "rad" else None
    out = [
        Var(
            "J",
            1,
            "Real",
            "parameter",
            "fixed",
            "inertia of every joint",
            start=1.0,
            initial="exact",
            unit=inertia,
            min=0.0,
            c_name="J",
        ),
        Var(
            "b",
            2,
            "Real",
            "parameter",
            "fixed",
            "viscous damping of every joint [N.m.s/rad]",
            start=0.0,
            initial="exact",
            c_name="B",
        ),
        Var(
            "kp",
            3,
            "Real",
            "parameter",
            "fixed",
            "tracking stiffness of the computed-torque law [1/s2]",
            start=400.0,
            initial="exact",
            unit="1/s2",
            c_name="KP",
        ),
        Var(
            "kd",
            4,
            "Real",
            "parameter",
            "fixed",
            "tracking damping of the computed-torque law [1/s]",
            start=40.0,
            initial="exact",
            unit="1/s",
            c_name="KD",
        ),
        Var(
            "substeps",
            5,
            "Integer",
            "parameter",
            "fixed",
            "RK4 substeps per communication step",
            start=10,
            initial="exact",
            min=1,
            c_name="SUBSTEPS",
        ),
        Var(
            "energy",
            10,
            "Real",
            "output",
            "continuous",
            "integral of sum_i |qd_i tau_i| dt",
            unit="J",
            initial="calculated",
            c_name="ENERGY",
        ),
        Var(
            "power",
            11,
            "Real",
            "output",
            "continuous",
            "sum_i |qd_i tau_i|",
            unit="W",
            initial="calculated",
            c_name="POWER",
        ),
    ]
    blocks: list[tuple[str, str, str, str, str | None, Sequence[float] | None]] = [
        ("q0", "parameter", "fixed", "initial position of joint {k}", unit, q0),
        ("q_d", "input", "continuous", "setpoint position of joint {k} (held over the step)", unit, q0),
        ("qd_d", "input", "continuous", "setpoint velocity of joint {k}", f"{unit}/s", [0.0] * n),
        ("qdd_d", "input", "continuous", "setpoint acceleration of joint {k}", f"{unit}/s2", [0.0] * n),
        ("q", "output", "continuous", "position of joint {k}", unit, None),
        ("qd", "output", "continuous", "velocity of joint {k}", f"{unit}/s", None),
        ("tau", "output", "continuous", "actuator effort of joint {k}", tq, None),
    ]
    for name, caus, var, desc, u, starts in blocks:
        out += vector(name, PLANT_VECTORS[name], n, caus, var, desc, u, starts)
    return out


def build_plant_fmu(
    q0: Sequence[float],
    out_path: str | os.PathLike[str],
    model_name: str = "JointsPlant",
    unit: str = "rad",
    step_size: float = 0.01,
) -> Path:
    """Writes the n-joint plant FMU (n = len(q0)) and returns its path."""
    n = len(q0)
    if not 1 <= n <= 16:
        raise FmuBuildError(f"1..16 joints, got {n}")
    if not model_name.isidentifier():
        raise FmuBuildError(f"model_name must be a C identifier, got {model_name!r}")
    src_c = SOURCE.read_bytes()
    common = common_sources()
    guid = guid_of(
        iter(
            [
                model_name.encode(),
                src_c,
                *(common[k] for k in sorted(common)),
                repr([float(x) for x in q0]).encode(),
                unit.encode(),
            ]
        )
    )
    variables = plant_variables(q0, unit)
    header = variables_header(
        variables,
        guid,
        model_name,
        PLANT_VECTORS,
        {"PLANT_DIM": str(n), "PLANT_Q0": "{" + ", ".join(float(x).hex() for x in q0) + "}"},
    )
    xml = model_xml(
        model_name,
        guid,
        f"{n}-joint computed-torque plant (ebplan)",
        variables,
        step_size=step_size,
        variable_step=True,
        source_files=(SOURCE.name, "fmi2_common.c"),
        tool="ebplan fmu plant",
    )
    return write_fmu(Path(out_path), model_name, xml, {SOURCE.name: src_c, "fmu_variables.h": header.encode()})
