"""PNG figures of a run, like the thesis's (matplotlib, the ``plot`` extra, Agg backend; imported only
for ``--plot``).

* ``budget_v.png``: the remaining budget ``J̃_B(k)`` and the decision variable ``v``;
* ``joints.png``: positions and setpoints, tracking errors, torques (or velocity commands);
* ``task_path.png``: the executed path in the task plane against the reference (X–Z for Tetis,
  x–y for the planar arms).
"""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import TYPE_CHECKING

from controller.extras import require

require("matplotlib", "ebplan sim --plot").use("Agg")
plt = require("matplotlib.pyplot", "ebplan sim --plot")

if TYPE_CHECKING:
    from sim.scenarios.runner import Result


def plot_result(result: Result, out_dir: FsPath) -> list[FsPath]:
    """Writes the figures into ``out_dir``; returns their paths."""
    tr = result.trace
    cfg = result.config
    t = tr["t"]
    kinematic = cfg.plant.kind == "kinematic"
    written: list[FsPath] = []

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax1.plot(t, tr["budget"])
    ax1.set_ylabel("budget J̃_B")
    ax1.grid(True)
    ax2.plot(t, tr["v"])
    ax2.set_ylabel("v")
    ax2.set_xlabel("t [s]")
    ax2.grid(True)
    fig.suptitle(f"{cfg.name}: budget and v")
    fig.tight_layout()
    p = out_dir / "budget_v.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    written.append(p)

    n = sum(1 for k in tr if k.startswith("q") and k[1:].isdigit())
    m = sum(1 for k in tr if k.startswith("x") and k[1:].isdigit())
    # the path's own components: task coordinates (kinematic scenarios) or joints
    comp = [(f"x{i + 1}", f"x{i + 1}_d") for i in range(m)] if kinematic else [
        (f"q{i + 1}", f"q{i + 1}_d") for i in range(n)]
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(8, 9))
    for meas, ref in comp:
        line = axs[0].plot(t, tr[meas], label=meas)[0]
        axs[0].plot(t, tr[ref], "--", lw=0.8, color=line.get_color())
        axs[1].plot(t, tr[ref] - tr[meas], label=meas, color=line.get_color())
    cmd = "u" if kinematic else "tau"
    for i in range(n):
        axs[2].plot(t, tr[f"{cmd}{i + 1}"], label=f"{cmd}{i + 1}")
    unit = "task units (mm, rad)" if kinematic else "rad"
    axs[0].set_ylabel(f"position [{unit}]")
    axs[1].set_ylabel(f"error reference − measured [{unit}]")
    axs[2].set_ylabel("joint velocity command [rad/s]" if kinematic else "torque [N·m]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        ax.grid(True)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{cfg.name}: positions, errors, {'commands' if kinematic else 'torques'}")
    fig.tight_layout()
    p = out_dir / "joints.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    written.append(p)

    if kinematic or cfg.plant.robot == "tetis":
        xs, xr, zs, zr, lab = tr["x1"], tr["x1_d"], tr["x3"], tr["x3_d"], ("x [mm]", "z [mm]")
    else:
        xs, xr = tr["x1"], tr["x1_d"]
        zs, zr = (tr["x2"], tr["x2_d"]) if "x2" in tr else (t, t)
        lab = ("x [m]", "y [m]")
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(xr, zr, "r-", lw=1.0, label="reference")
    ax.plot(xs, zs, "b-", lw=0.8, label="executed")
    ax.plot(xs[:1], zs[:1], "ko", label="start")
    ax.set_xlabel(lab[0])
    ax.set_ylabel(lab[1])
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True)
    ax.legend()
    ax.set_title(f"{cfg.name}: task-space path")
    fig.tight_layout()
    p = out_dir / "task_path.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    written.append(p)
    return written
