"""Stage 1 of tsodso: the TSO's transmission case, FC-UC with pricing, and frequency dynamics.

Pure domain modules (no rclpy): ``case`` (modified 6-bus case), ``inputs`` (one day's profiles
and EV bounds), ``formulation`` and ``model`` (the FC-UC's rows), ``security`` (inertia, RoCoF,
qss and nadir constraints, pre-checks), ``commitment`` (the MIP with SCIP), ``pricing`` (the
fixed-commitment SOCP: LMPs and λFR), ``result`` (``DayAheadResult``), ``fcuc`` (the entry point
``solve_day_ahead``), ``schedules`` (the one day-ahead solve path and its cache), ``day_ahead``
(a scenario's planner and message fields), ``frequency`` (post-fault swing-equation simulation),
``scenario_section`` (the scenario's ``tso`` keys). ``node.py`` is the ROS node.
"""
