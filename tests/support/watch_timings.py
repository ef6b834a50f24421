"""How fast the drive set notices what happens to idle drives: ``python -m tests.support.watch_timings``.

In process, on a python-can virtual bus with four simulated EPOS2 drives (:mod:`tests.support.can_rig`),
each repetition measures, with the drives disabled and ``watch()`` polled once per period:
an EMCY (0x4210, its cause still present) until its event; ``reset()`` with that drive stuck in
FAULT; a power cut until the heartbeat-lost event, the power back until the boot-up event;
``enable()`` with that drive configured again; a second master's ``start()`` until it is refused.
Prints min / median / max per figure (docs/faults.md quotes them). Timings, not assertions: the
tests assert bounds.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import time
from collections.abc import Callable

from drivers.bus import BusSpec, open_bus
from drivers.epos2 import Epos2Axes
from drivers.errors import OtherMasterError
from drivers.status import DriveEvent, EventKind
from tests.support.can_rig import SYNC_S, axes_config, rig


async def _until(axes: Epos2Axes, done: Callable[[list[DriveEvent]], bool], limit_s: float = 3.0) -> float:
    t0 = time.monotonic()
    events: list[DriveEvent] = []
    while time.monotonic() - t0 < limit_s:
        events += axes.watch().events
        if done(events):
            return time.monotonic() - t0
        await asyncio.sleep(SYNC_S)
    raise TimeoutError(f"not seen within {limit_s} s: {events}")


def _has(kind: EventKind) -> Callable[[list[DriveEvent]], bool]:
    return lambda events: any(e.kind is kind for e in events)


async def _once(k: int) -> dict[str, float]:
    spec = BusSpec(interface="virtual", channel=f"watch-timings-{k}")
    cfg = axes_config(master_listen_s=0.3, producer_heartbeat_ms=100, drive_heartbeat_timeout_s=0.35)
    out: dict[str, float] = {}
    async with rig(spec, cfg) as r:
        await r.axes.start()
        await r.axes.disable()
        r.axes.watch()
        r.sim.inject_fault(3, 0x4210, persistent=True)
        out["idle EMCY → event"] = await _until(r.axes, _has(EventKind.EMCY))
        t0 = time.monotonic()
        await r.axes.reset()
        out["reset() with a drive stuck in FAULT"] = time.monotonic() - t0
        r.sim.clear_fault_cause(3)
        await r.axes.reset()
        r.axes.watch()
        r.sim.power_off(2)
        out["power cut → heartbeat-lost event"] = await _until(r.axes, _has(EventKind.HEARTBEAT_LOST))
        r.sim.power_on(2)
        out["power back → boot-up event"] = await _until(r.axes, _has(EventKind.REBOOTED))
        t0 = time.monotonic()
        await r.axes.enable()
        out["enable() configuring that drive again"] = time.monotonic() - t0
        await r.axes.disable()
        second = Epos2Axes(cfg, open_bus(spec), SYNC_S)
        t0 = time.monotonic()
        try:
            await second.start()
        except OtherMasterError:
            out["a second master's start() → refused"] = time.monotonic() - t0
        finally:
            await second.close()
    return out


async def _main(repeat: int) -> None:
    runs = [await _once(k) for k in range(repeat)]
    for name in runs[0]:
        v = [r[name] for r in runs]
        sys.stdout.write(
            f"{name}: min {min(v):.3f} s, median {statistics.median(v):.3f} s, max {max(v):.3f} s ({repeat} runs)\n"
        )


def main() -> None:
    """Run the measurements (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeat", type=int, default=5)
    asyncio.run(_main(p.parse_args().repeat))


if __name__ == "__main__":
    main()
