"""EV agents: fleet and mobility, action mapping and reward, the shared policy (pure modules).

None of these modules import ``rclpy``; ``node.py`` wraps them into an EV-host node.
"""
