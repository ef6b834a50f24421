"""A master holding the bus idle, as a process: ``python -m tests.support.idle_master --port P``.

It starts the EPOS2 driver on a socketcand hub (four axes, nodes 1..4), disables the drives (the
host then beats from its thread) and prints ``idle``; from then on it looks at the bus once per
period, as an idle daemon's hold cycle does (:meth:`drivers.epos2.Epos2Axes.watch`), and prints
every event as a JSON line ``{"event": kind, "axis": k, "text": ..., "cob_ids": [...]}``. A stdin
line ``enable`` tries to enable and prints ``{"enable": "ok"}`` or ``{"enable": "refused", "error":
..., "cob_ids": [...]}``. It ends (drives disabled, bus released) when stdin closes.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import threading
from collections.abc import Sequence

from drivers.bus import open_bus
from drivers.epos2 import Epos2Axes
from drivers.errors import DriveError, OtherMasterError
from tests.support.can_rig import SYNC_S, axes_config


def _say(obj: dict[str, object]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


async def _main(port: int, listen_s: float) -> int:
    cfg = axes_config(interface="socketcand", channel="can0", port=port, master_listen_s=listen_s)
    axes = Epos2Axes(cfg, await asyncio.to_thread(open_bus, cfg), SYNC_S)
    loop = asyncio.get_running_loop()
    lines: asyncio.Queue[str | None] = asyncio.Queue()

    def read_stdin() -> None:
        for line in sys.stdin:
            loop.call_soon_threadsafe(lines.put_nowait, line.strip())
        loop.call_soon_threadsafe(lines.put_nowait, None)

    try:
        await axes.start()
        await axes.disable()
        _say({"state": "idle"})
        threading.Thread(target=read_stdin, daemon=True).start()
        while True:
            for e in axes.watch().events:
                _say({"event": e.kind.value, "axis": e.axis, "text": e.text, "cob_ids": [t.cob_id for t in e.traffic]})
            try:
                line = await asyncio.wait_for(lines.get(), SYNC_S)
            except TimeoutError:
                continue
            if line is None:
                return 0
            if line == "enable":
                try:
                    await axes.enable()
                    _say({"enable": "ok"})
                    await axes.disable()
                except OtherMasterError as exc:
                    _say({"enable": "refused", "error": str(exc), "cob_ids": [t.cob_id for t in exc.traffic]})
                except DriveError as exc:
                    _say({"enable": "failed", "error": str(exc)})
    except DriveError as exc:
        _say({"error": str(exc)})
        return 3
    finally:
        await axes.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the idle master until stdin closes (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--port", type=int, required=True, help="the socketcand hub's port on 127.0.0.1")
    p.add_argument("--listen", type=float, default=0.3, help="master_listen_s [s]")
    a = p.parse_args(argv)
    return asyncio.run(_main(a.port, a.listen))


if __name__ == "__main__":
    raise SystemExit(main())
