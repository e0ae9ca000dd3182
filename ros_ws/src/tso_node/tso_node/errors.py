"""The errors of the stage-1 solve (FC-UC and pricing); ``tso_node.fcuc`` re-exports them."""

from __future__ import annotations


class SecurityInfeasibleError(ValueError):
    """The day cannot be made frequency-secure / balanced: names the family and first period."""

    def __init__(self, family: str, period: int | None, detail: str) -> None:
        self.family = family
        self.period = period
        where = f" in period {period}" if period is not None else ""
        super().__init__(f"FC-UC infeasible: {family} cannot be met{where}: {detail}")


class EvForecastError(ValueError):
    """The EV forecast is inconsistent (an agent cannot meet its own energy needs)."""


class CommitmentTimeoutError(RuntimeError):
    """SCIP hit its time limit before finding any feasible commitment."""


class SolverError(RuntimeError):
    """A solver failed (numerical trouble); the message carries its status."""


__all__ = ["CommitmentTimeoutError", "EvForecastError", "SecurityInfeasibleError", "SolverError"]
