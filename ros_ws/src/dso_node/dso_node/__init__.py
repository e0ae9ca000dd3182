"""Stage 2 grid of tsodso: feeders, SimBench profiles and the DistFlow SOCP with its LMPs.

Pure domain modules (no ``rclpy``); ``node.py`` wraps them in a ROS node.
"""
