"""``ebplan``: the energy-budget trajectory controller and its tools, on one command line.

The command groups live in :mod:`controller.commands` (one module each); this module assembles
them, adds ``--version`` and is the one top-level handler: a missing optional dependency is one
line and exit 2, never a traceback. The conventions every command follows: a scenario is the
positional ``SCENARIO`` (with ``--variant``, ``--set``); ``--config FILE`` is always a service
configuration; ``--out`` is where outputs go; ``--connect`` is a Zenoh endpoint of the service.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

DESCRIPTION = (
    "ebplan: follow a robot's path as fast as its remaining energy allows, and finish with that energy "
    "used (Cunha 2020, RHPC-Newton)."
)
EPILOG = """the robot:
  serve / ctl        the controller daemon (the systemd unit) and the commands it takes
  run                one path, then exit (no --config: the embedded demo)
  calibrate          measure budget.measured_per_model in a reference run
  home / drives scan commissioning: home the axes with a reference; list the drives on the bus
watching it:
  monitor / record / view   print / record (MCAP) / serve to Foxglove a running service's telemetry
its files:
  plot / trace-recover / config   figures of a run or recording; rebuild a killed run's trace; the config
simulation:
  sim / thesis / fmu  thesis scenarios in closed loop; planner-level experiments; the FMU (build, plant, cosim)
measurements:
  bench / bench-loop / energy-table
shell:
  completion         eval "$(ebplan completion bash)"

ebplan COMMAND --help says more; docs/config.md is the configuration reference."""


def version() -> str:
    """``ebplan 0.1.0 (kernel 1a2b3c, Python 3.11.7)``."""
    import platform

    from controller.views.mcap_file import ebplan_version

    try:
        from controller.planner import _binding

        kernel = f"kernel {_binding.source_digest()}, "
    except (ImportError, OSError):
        kernel = ""
    return f"ebplan {ebplan_version()} ({kernel}Python {platform.python_version()})"


class _Version(argparse.Action):
    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kw: object) -> None:
        super().__init__(option_strings, dest=dest, nargs=0, help="print the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: object) -> None:
        sys.stdout.write(version() + "\n")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The whole command line."""
    from controller.commands import completion, daemon, files, service, sim, telemetry, tools
    from fmu.cli import add_parsers as add_fmu

    parser = argparse.ArgumentParser(
        prog="ebplan", description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    daemon.register(sub)
    service.register(sub)
    telemetry.register(sub)
    files.register(sub)
    sim.register(sub)
    add_fmu(sub)
    tools.register(sub)
    completion.register(sub, parser)
    return parser


#: former spellings: (old argv prefix, new argv prefix)
RENAMED = ((["cosim"], ["fmu", "cosim"]),)


def _renamed(argv: list[str]) -> list[str]:
    for old, new in RENAMED:
        if argv[: len(old)] == old:
            sys.stderr.write(f"ebplan: `ebplan {' '.join(old)}` is now `ebplan {' '.join(new)}`\n")
            return new + argv[len(old) :]
    if argv[:2] in (["fmu", "build"], ["fmu", "plant"]) and "--config" in argv:
        k = argv.index("--config")  # the former --config SCENARIO: the scenario is the argument now
        if k + 1 < len(argv) and not any(a for a in argv[2:k] if not a.startswith("-")):
            sys.stderr.write(
                f"ebplan: `{' '.join(argv[:2])} --config SCENARIO` is now `ebplan {' '.join(argv[:2])} "
                "SCENARIO` (--config is a service configuration everywhere)\n"
            )
            return [*argv[:2], argv[k + 1], *argv[2:k], *argv[k + 2 :]]
    return argv


def _pin_install() -> None:
    """Keep importing from the venv this process started in when it was started through a symlink
    (the unit's ``/opt/ebplan/current``, which ``deploy/upgrade.sh`` moves): ``sys.path`` names the
    venv's real directory, so a lazy import after an upgrade cannot load the new version's code."""
    prefix = sys.prefix
    real = os.path.realpath(prefix)
    if real != prefix:
        sys.path[:] = [real + p[len(prefix) :] if p == prefix or p.startswith(prefix + os.sep) else p for p in sys.path]


def main(argv: Sequence[str] | None = None) -> int:
    _pin_install()
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] == "run":  # a stop at any moment, even while the imports below run
        from controller.stopping import StopRequested, stop_signals

        try:
            with stop_signals():
                return _main(args_list)
        except StopRequested as stop:
            sys.stderr.write(f"ebplan run: stopped on request ({stop}) before the drives were started\n")
            return 0
    return _main(args_list)


def _main(argv: list[str]) -> int:
    from controller.commands.daemon import DELEGATED
    from controller.extras import MissingExtraError

    try:
        if argv and argv[0] in DELEGATED:
            return DELEGATED[argv[0]](argv[1:])
        parser = build_parser()
        try:
            args = parser.parse_args(_renamed(argv))
        except SystemExit as exc:  # --help, --version, a usage error (argparse: 2)
            return int(exc.code) if isinstance(exc.code, int) else 2
        return int(args.func(args))
    except MissingExtraError as exc:  # an optional dependency (pyproject extras): one line, no traceback
        sys.stderr.write(f"{exc}\n")
        return 2


if __name__ == "__main__":
    sys.exit(main())
