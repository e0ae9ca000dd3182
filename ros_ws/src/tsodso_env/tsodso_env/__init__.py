"""The environment that composes TSO, DSO and EVs for training and evaluation (pure, no rclpy)."""
