"""Learning: PPO, the LAPG lazy-aggregation rule (LA-DPPO), DPPO, independent PPO, the trainer."""
