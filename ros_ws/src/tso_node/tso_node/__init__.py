"""Stage 1 of tsodso: the TSO's transmission case, FC-UC with pricing, and frequency dynamics.

Pure domain modules (no rclpy): ``case`` (modified 6-bus case), ``fcuc`` (day-ahead FC-UC and
its LMP / FR prices), ``frequency`` (post-fault swing-equation simulation).
"""
