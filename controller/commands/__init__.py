"""The command groups of ``ebplan`` (one module each; :mod:`controller.cli` assembles them).

- :mod:`.daemon`: ``serve``, ``ctl`` (the daemon, :mod:`controller.daemon`, and its commands);
- :mod:`.service`: ``run``, ``calibrate`` (one path on the robot);
- :mod:`.telemetry`: ``monitor``, ``record``, ``view`` (watching a running service);
- :mod:`.files`: ``plot``, ``trace-recover``, ``config show|schema`` (a run's files, the config);
- :mod:`.sim`: ``sim``, ``thesis`` (the thesis scenarios);
- ``fmu build|plant|cosim`` (:mod:`fmu.cli`);
- :mod:`.tools`: ``bench``, ``bench-loop``, ``energy-table`` (measurements);
- :mod:`.completion`: ``completion bash|zsh``.

Each module has ``register(subparsers)``; the conventions every command follows are in
:mod:`.common` (a scenario is a positional ``SCENARIO`` with ``--variant``/``--set``; ``--config``
is always a service configuration file; ``--out`` is where outputs go; ``--connect`` a Zenoh
endpoint of the service).
"""
