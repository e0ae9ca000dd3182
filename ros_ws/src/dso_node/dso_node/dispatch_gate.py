"""Which ``/ev/dispatch`` messages the DSO may settle: application-level access control.

Pure (no rclpy). Anyone on the DDS domain can publish on ``/ev/dispatch`` (without DDS security,
see docs/security.md). The DSO settles a dispatch only if

* it comes from a host it expects, and every EV in it belongs to that host's group, at that EV's
  bus (names, ids and buses: anyone can copy them, so this stops honest mistakes only);
* it is physically plausible: no power for an EV the host itself reports unplugged, and P and
  P² + Q² within the EV's charger limits P̄ and S̄ (whatever the signature);
* with ``run.security: signed``, it is signed with that host's key (:mod:`tsodso_core.signing`)
  for this run's nonce and for the tick now open, over the payload it carries. This is what
  keeps a participant that copies a host's name from taking its place.

Everything else is rejected, counted per (host, cause) and never settled.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tsodso_core.signed import DISPATCH, verify
from tsodso_core.signing import NOT_OPEN, Verifier

UNEXPECTED_HOST = "host not expected"
FOREIGN_EVS = "EV ids outside the host's group"
WRONG_BUS = "EV at another bus than its station's"
UNKNOWN_BUS = "bus not on the feeder"
MALFORMED = "malformed (array lengths differ, duplicate EV ids or non-finite values)"
SECOND_DISPATCH = "second dispatch for a tick (the first one stands)"
POWER_UNPLUGGED = "power for an EV its host reports unplugged"
OVER_LIMIT = "power beyond the EV's charger limit"
# Tolerances of the plausibility check: rounding in the host's action mapping, never a real kW.
LIMIT_RTOL, LIMIT_ATOL_KW = 1e-9, 1e-9

ARRAY_FIELDS = ("bus", "connected", "p_kw", "q_kvar", "fr_kw", "fr_scheduled_kw", "energy_kwh")
FLOAT_FIELDS = ("p_kw", "q_kvar", "fr_kw", "fr_scheduled_kw", "energy_kwh")


def parse_host_groups(text: str) -> dict[str, dict[str, int]]:
    """The ``host_groups`` parameter: JSON ``{host: {ev_id: IEEE bus}}`` ('' = none known)."""
    if not text.strip():
        return {}
    try:
        raw = json.loads(text)
        return {str(h): {str(e): int(b) for e, b in evs.items()} for h, evs in raw.items()}
    except (ValueError, AttributeError, TypeError) as exc:
        raise ValueError(
            f"parameter host_groups is not JSON of {{host: {{ev_id: bus}}}} ({exc}): "
            "let scripts/launch.py write it, or give '' to check no groups"
        ) from None


class DispatchGate:
    """Accepts or rejects each dispatch; keeps the counts of what it rejected and why.

    ``groups`` maps a host to its EVs and their buses. An expected host without an entry (a
    ``run.external_hosts`` name the scenario does not plan) has its EV ids unchecked, but its
    buses must be on the feeder and its message well formed. ``limits`` maps an EV id to its
    (P̄ kW, S̄ kVA); an EV without an entry has only the unplugged rule checked. ``verifier``
    (run.security: signed) holds the hosts' public keys; None checks no signature.
    """

    def __init__(
        self,
        expected_hosts: Sequence[str],
        groups: Mapping[str, Mapping[str, int]],
        feeder_buses: Sequence[int],
        limits: Mapping[str, tuple[float, float]] | None = None,
        verifier: Verifier | None = None,
    ) -> None:
        self.expected = set(expected_hosts)
        self.groups = {h: dict(g) for h, g in groups.items()}
        self.feeder_buses = {int(b) for b in feeder_buses}
        self.limits = dict(limits or {})
        self.verifier = verifier
        self._bounds_cache: dict[tuple[str, ...], tuple] = {}
        self.rejected: Counter[tuple[str, str]] = Counter()

    def check(self, host: str, ev_ids: Sequence[str], fields: Mapping[str, Sequence[Any]]) -> str:
        """'' if the dispatch may be settled, else the cause of its rejection."""
        if host not in self.expected:
            return UNEXPECTED_HOST
        n = len(ev_ids)
        if len(set(ev_ids)) != n or any(len(fields[f]) != n for f in ARRAY_FIELDS):
            return MALFORMED
        for f in FLOAT_FIELDS:
            if not np.isfinite(np.asarray(fields[f], dtype=float)).all():
                return MALFORMED
        buses = [int(b) for b in fields["bus"]]
        if not self.feeder_buses.issuperset(buses):
            return UNKNOWN_BUS
        group = self.groups.get(host)
        if group is not None:
            if not group.keys() >= set(ev_ids):
                return FOREIGN_EVS
            if [group[e] for e in ev_ids] != buses:
                return WRONG_BUS
        return self.implausible(ev_ids, fields)

    def implausible(self, ev_ids: Sequence[str], fields: Mapping[str, Sequence[Any]]) -> str:
        """'' if every EV's P, Q and R are physically possible, else the cause."""
        conn = np.asarray(fields["connected"], dtype=bool)
        p, q, r = (np.asarray(fields[f], dtype=float) for f in ("p_kw", "q_kvar", "fr_kw"))
        if (~conn & ((p != 0.0) | (q != 0.0) | (r != 0.0))).any():
            return POWER_UNPLUGGED
        known, p_max, s_bound = self._bounds(tuple(ev_ids))
        if not len(known):
            return ""
        pk, qk, rk = p[known], q[known], r[known]
        if (
            (np.abs(pk) > p_max).any()
            or (pk * pk + qk * qk > s_bound).any()
            or (rk < -LIMIT_ATOL_KW).any()
            or (rk > pk + p_max).any()  # upward reserve: P - R must stay >= -P̄
        ):
            return OVER_LIMIT
        return ""

    def _bounds(self, ev_ids: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices of the EVs with known limits, their P̄ and S̄² with the tolerances (cached:
        a host sends the same EVs every tick)."""
        hit = self._bounds_cache.get(ev_ids)
        if hit is None:
            known = np.array([i for i, e in enumerate(ev_ids) if e in self.limits], dtype=int)
            lim = np.array([self.limits[ev_ids[i]] for i in known], dtype=float).reshape(-1, 2)
            p_max = lim[:, 0] * (1 + LIMIT_RTOL) + LIMIT_ATOL_KW
            s_bound = (lim[:, 1] * (1 + LIMIT_RTOL) + LIMIT_ATOL_KW) ** 2
            hit = self._bounds_cache[ev_ids] = (known, p_max, s_bound)
            if len(self._bounds_cache) > 4096:  # one entry per host and EV set: never many
                self._bounds_cache.clear()
        return hit

    def check_message(self, msg: Any, run_id: str, tick_open: int) -> str:
        """'' if an EvDispatch may be settled for the tick now open, else the cause.

        Without a verifier the tick is not checked here (the node ignores earlier ticks and
        keeps later ones, as it always did); with one, a dispatch must be signed by its host
        for ``run_id`` and for ``tick_open`` exactly.
        """
        fields = {f: getattr(msg, f) for f in ARRAY_FIELDS}
        cause = self.check(msg.host, list(msg.ev_id), fields)
        if cause or self.verifier is None:
            return cause
        cause = verify(self.verifier, msg, DISPATCH, int(msg.tick), msg.host, run_id)
        if cause:
            return cause
        return NOT_OPEN if int(msg.tick) != int(tick_open) else ""

    def reject(self, host: str, cause: str) -> int:
        """Count one rejection; returns how many of this (host, cause) there were so far."""
        self.rejected[(host, cause)] += 1
        return self.rejected[(host, cause)]

    @staticmethod
    def should_log(count: int) -> bool:
        """Throttle: log the 1st, 2nd, 4th, 8th, … rejection of one (host, cause)."""
        return count & (count - 1) == 0

    @property
    def n_rejected(self) -> int:
        return sum(self.rejected.values())

    def summary(self) -> dict[str, Any]:
        """For summary.json: the total and one entry per (host, cause)."""
        return {
            "n_rejected": self.n_rejected,
            "by_host": [
                {"host": h, "cause": c, "count": n} for (h, c), n in sorted(self.rejected.items())
            ],
        }


def hosts_announced(
    expected: Sequence[str], named: Sequence[str], publisher_nodes: Sequence[str]
) -> bool:
    """Before tick 0: are the expected hosts up, judged by the nodes publishing /ev/dispatch?

    A host of ``named`` (planned, so its node name is its host name) must be among them, so a
    stray publisher cannot stand in for it; for the others only the number of publishers
    counts (a host started outside the plan may run under another node name).
    """
    return set(named) <= set(publisher_nodes) and len(publisher_nodes) >= len(expected)
