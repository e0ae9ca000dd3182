"""Stage 2 grid of tsodso: feeders, SimBench profiles and the DistFlow SOCP with its LMPs.

Pure domain modules (no ``rclpy``): ``feeder`` (IEEE 33/69-bus cases), ``profiles`` (SimBench
demand and PV per bus), ``devices`` (PV, DG, stations, grid settings), ``distflow`` (the conic
model, solved per tick, with exact relaxation), ``day`` (a day of ticks, prices, summary),
``scenario_section`` (the scenario's ``dso`` keys); ``node.py`` wraps them in a ROS node.
"""
