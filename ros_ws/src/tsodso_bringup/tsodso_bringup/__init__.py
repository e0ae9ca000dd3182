"""Bringup: the plan of which nodes a scenario starts (the top layer, as in ROS bringup)."""
