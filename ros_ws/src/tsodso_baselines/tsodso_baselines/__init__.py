"""Model-based baselines: the perfect-foresight oracle and ADMM distributed control."""
