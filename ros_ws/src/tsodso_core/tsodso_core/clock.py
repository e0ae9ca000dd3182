"""The one tick clock of tsodso: 15-minute ticks, 96 a day, from midnight of the simulated day.

Stage 1 calls them periods and stage 2 ticks; they are the same 15 minutes (paper Sec. III).
Simulated time on ``/clock`` starts at midnight UTC of the scenario's day.
"""

from __future__ import annotations

import datetime as dt

TICK_S = 900.0  # one tick (period) = 15 minutes, in seconds
TICK_H = TICK_S / 3600.0  # = 0.25 h, the Δt of eqs. ev storage soc and reward dso
TICKS_PER_DAY = 96


def day_start(day: dt.date) -> dt.datetime:
    """Midnight UTC of ``day``: the simulated time of tick 0."""
    return dt.datetime(day.year, day.month, day.day, tzinfo=dt.UTC)


def tick_time(day: dt.date, tick: int) -> dt.datetime:
    """Simulated start time of ``tick`` on ``day``."""
    return day_start(day) + dt.timedelta(seconds=tick * TICK_S)


def tick_of(stamp_s: float, day: dt.date) -> int:
    """The tick whose start is the simulated time ``stamp_s`` (seconds since the epoch)."""
    return round((stamp_s - day_start(day).timestamp()) / TICK_S)
