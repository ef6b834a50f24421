"""Native FMI 2.0 Co-Simulation FMU of the planner, and a co-simulation master.

- ``fmu.build``: ``build_fmu(planner, out_path)`` exports a planner (either timing: its tables and
  parameter block) as an FMU whose binary is the kernel (``controller/planner/kernel.c``,
  ``timing.c``), the planner's model ``fmu/c/planner_model.c`` and the FMI plumbing written once
  for every FMU, ``fmu/c/fmi2_common.c`` (Reference-FMUs layout), compiled at build time with the
  system C compiler and the project's FMI 2.0 headers; ``planner_for(name)`` (``fmu.scenarios``)
  builds the planners of named scenarios. The variables are declared once (``fmu.variables``, from
  controller/planner/layout.py) into modelDescription.xml and the binary's ``fmu_variables.h``.
- ``fmu.plant``: the n-joint plant FMU (``fmu/c/plant_model.c`` on the same plumbing).
- ``fmu.cosim``: ``PlannerFmu`` (one FMU2Slave instance) and ``run_cosim`` (fixed-step master
  against the scenario's model budget meter, writes ``trace.csv`` / ``summary.json``).
- ``fmu.cli``: ``add_parsers(subparsers)`` registers ``ebplan fmu build`` and ``ebplan cosim``.
- ``tools.fmu_bench``: ``main()`` prints doStep medians (FMPy, C host) beside ``Planner.step()``.

FMU semantics: one ``doStep`` of exactly ``dt`` (the period the lifted system was discretized
at; anything else is fmi2Error with a logged message) is one ``ebp_step``: it reads ``budget``
at t_k and outputs the setpoint of tick k (computed from z_k) at t_{k+1}, like ``planner.out``
after ``planner.step()``. ``v_reset`` is level-triggered: at every step where it is true, v
starts from ``v_override`` (clamped to [v_min, v_max]) before that tick's update. Bad budgets
give ``status < 0`` and a finite safe setpoint, never NaN.
"""
