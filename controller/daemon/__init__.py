"""The controller daemon (``ebplan serve``): a long-lived process an operator or a cell controller
commands over Zenoh, and its client (``ebplan ctl``).

- :mod:`.states` — the state machine as data (states, commands, transitions);
- :mod:`.protocol` — the request/reply JSON (pydantic models, JSON Schema);
- :mod:`.lease` — one command source at a time;
- :mod:`.moves` — hold, jog and goto-start setpoints (slow, limited);
- :mod:`.security` — the Zenoh login and access control of the command keys;
- :mod:`.daemon` — the daemon's lifecycle: start-up, the state machine, the cycle, faults, wind-down;
- :mod:`.commands` — the command dispatch: each query parsed, checked, carried out, answered;
- :mod:`.cycle` — its own motion between runs (hold, jog, goto-start, ramp) on the run core's clock
  and command law;
- :mod:`.runs` — a run per ``run`` command: the run core, its record, its summary;
- :mod:`.errors` — the start-up error;
- :mod:`.entry` — ``ebplan serve`` from arguments to exit code; :mod:`.ctl` — ``ebplan ctl``.
"""
