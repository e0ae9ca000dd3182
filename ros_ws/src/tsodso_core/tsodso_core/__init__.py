"""Shared pure helpers of tsodso: scenario schema, run folders, the EV-fleet day forecast."""
