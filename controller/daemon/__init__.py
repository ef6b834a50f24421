"""The controller daemon (``ebplan serve``): a long-lived process an operator or a cell controller
commands over Zenoh, and its client (``ebplan ctl``).

- :mod:`.states` — the state machine as data (states, commands, transitions);
- :mod:`.protocol` — the request/reply JSON (pydantic models, JSON Schema);
- :mod:`.lease` — one command source at a time;
- :mod:`.moves` — hold, jog and goto-start setpoints (slow, limited);
- :mod:`.security` — the Zenoh login and access control of the command keys;
- :mod:`.daemon` — the daemon itself: the drive set opened once, the control loop whenever the
  drives are enabled, a run record per ``run``;
- :mod:`.entry` — ``ebplan serve`` from arguments to exit code; :mod:`.ctl` — ``ebplan ctl``.
"""
