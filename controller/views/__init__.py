"""Where robotics engineers look: MCAP files, the live Foxglove view, the layout and the figures.

- :mod:`.schemas`: the JSON Schemas of every channel (ours and Foxglove's, vendored);
- :mod:`.channels`: the topics, and the translation of telemetry into their messages;
- :mod:`.mcap_file`: writing, reading, checking and recovering MCAP files;
- :mod:`.run_file`: a run's own ``run.mcap`` from its trace (service, sim, cosim);
- :mod:`.recorder`: ``ebplan record``: the telemetry of a running service into an MCAP file;
- :mod:`.live`: ``ebplan view``: the telemetry as a Foxglove WebSocket server (extra ``view``);
- :mod:`.layout`: the saved Foxglove layout (``layout.json``);
- :mod:`.figures`: the figures of a trace, a run file or a recording (one module for all).
"""
