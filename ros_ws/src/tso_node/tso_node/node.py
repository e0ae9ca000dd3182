"""The TSO node: solves the day-ahead FC-UC and publishes it latched on ``/tso/day_ahead``.

At start (and whenever ``/clock`` crosses into a day that has no schedule yet) it solves the
scenario's day with :mod:`tso_node.day_ahead`, writes ``day_ahead.json`` and figures into the run
folder, and publishes the schedule (reliable, transient_local, depth 1, so late joiners get it).
With firm FR (``ev.fr_delivery: firm``) that first round goes out with ``first_round`` true; the EV
hosts answer on ``/ev/reserve_offer`` with what their EVs can hold (R̂), and once every agent has
an offer (or ``firm_offer_wait_s`` has passed: the silent ones count as offering nothing) the
TSO re-plans with them (:mod:`tso_node.firm_replan`) and publishes the final schedule.
Services: ``/tso/solve_day_ahead`` (re-solve a day) and ``/tso/simulate_contingency`` (post-fault
frequency of one period). Domain logic lives in the pure modules; this file only moves data.
"""

from __future__ import annotations

import datetime as dt
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from tso_node.day_ahead import DayAheadPlanner, OfferBook, message_fields, summary_lines
from tso_node.fcuc import DayAheadResult
from tso_node.figures import plot_day_ahead
from tso_node.frequency import simulate_schedule_period
from tsodso_core.ros import (
    HOST_GROUPS_PARAMETER,
    KEYSTORE_PARAMETER,
    QOS_LATCHED,
    QOS_LATCHED_OFFERS,
    QOS_STREAM,
    Bounds,
    declare_parameters,
    host_agents,
    spin_node,
)
from tsodso_core.runfolder import write_json
from tsodso_core.scenario import ScenarioError, firm_fr, load_scenario
from tsodso_core.signed import (
    DAY_AHEAD,
    RESERVE_OFFER,
    seal,
    verify,
)
from tsodso_core.signing import Signer, Verifier, load_party, new_run_id
from tsodso_msgs.msg import DayAheadSchedule, ReserveOffer
from tsodso_msgs.srv import SimulateContingency, SolveDayAhead

PARAMETERS = {
    "scenario": (ParameterType.PARAMETER_STRING, "", "resolved scenario YAML of the run"),
    "run_dir": (
        ParameterType.PARAMETER_STRING,
        "",
        "run folder for day_ahead.json and figures ('' = write nothing)",
    ),
    "day": (ParameterType.PARAMETER_STRING, "", "day override, YYYY-MM-DD (2016)"),
    "time_limit_s": (
        ParameterType.PARAMETER_DOUBLE,
        0.0,
        "unit-commitment time limit (0 = the scenario's tso.time_limit_s)",
        Bounds(0.0),
    ),
    "mip_gap": (
        ParameterType.PARAMETER_DOUBLE,
        -1.0,
        "relative MIP gap, at most 1 (negative = the scenario's tso.mip_gap)",
        Bounds(-1.0, 1.0),
    ),
    "node_limit": (
        ParameterType.PARAMETER_INTEGER,
        0,
        "unit-commitment branch-and-bound nodes (0 = the scenario's tso.node_limit)",
        Bounds(0),
    ),
    "firm_offer_wait_s": (
        ParameterType.PARAMETER_DOUBLE,
        120.0,
        "firm FR: wall seconds to wait for every EV's offer before re-planning without them",
        Bounds(0.0),
    ),
    "keystore": KEYSTORE_PARAMETER,
    "host_groups": HOST_GROUPS_PARAMETER,
}
FOREIGN_AGENTS = "EV agents outside the host's group"
PUBLISHED = "published /tso/day_ahead"  # logged with the final schedule (for people to read)


class TsoNode(Node):
    """Thin ROS wrapper of :class:`tso_node.day_ahead.DayAheadPlanner`."""

    def __init__(self) -> None:
        super().__init__("tso_node")
        p = declare_parameters(self, PARAMETERS)
        self.scenario = load_scenario(p["scenario"], {"day": p["day"]} if p["day"] else None)
        self.planner = DayAheadPlanner.from_scenario(self.scenario)
        if p["time_limit_s"] > 0:
            self.planner.time_limit_s = float(p["time_limit_s"])
        if p["mip_gap"] >= 0:
            self.planner.mip_gap = float(p["mip_gap"])
        if p["node_limit"] > 0:
            self.planner.node_limit = int(p["node_limit"])
        self.run_dir = Path(p["run_dir"]) if p["run_dir"] else None
        self.result: DayAheadResult | None = None
        self.firm = firm_fr(self.scenario)
        self.offer_wait_s = float(p["firm_offer_wait_s"])
        self.offers: OfferBook | None = None  # firm FR: the offers for the first round out
        self.offers_since = 0.0
        self.signer: Signer | None = None
        self.verifier: Verifier | None = None
        if self.scenario["run"]["security"] == "signed":
            self.signer, self.verifier = load_party(p["keystore"], self.get_name())
        self.round_id = ""  # run id of the schedule out (firm offers answer it)
        self.offers_rejected: Counter[tuple[str, str]] = Counter()
        self.groups = host_agents(p["host_groups"])
        self.pub = self.create_publisher(DayAheadSchedule, "/tso/day_ahead", QOS_LATCHED)
        if self.firm:
            self.create_subscription(
                ReserveOffer, "/ev/reserve_offer", self._on_offer, QOS_LATCHED_OFFERS
            )
            steady = RosClock(clock_type=ClockType.STEADY_TIME)  # /clock waits for the DSO
            self.create_timer(1.0, self._on_offer_deadline, clock=steady)
        self.create_service(SolveDayAhead, "/tso/solve_day_ahead", self._on_solve)
        self.create_service(SimulateContingency, "/tso/simulate_contingency", self._on_contingency)
        self.create_subscription(Clock, "/clock", self._on_clock, QOS_STREAM)

    # --- solving and publishing -------------------------------------------------------------
    def solve_and_publish(self, day: dt.date) -> DayAheadSchedule:
        self.get_logger().info(f"solving the day-ahead FC-UC for {day.isoformat()} ...")
        result = self.planner.solve(day)
        for line in summary_lines(result):
            self.get_logger().info(line)
        self.round_id = new_run_id() if self.signer is not None else ""
        if self.firm:  # the first round: the re-plan follows the EVs' offers (_replan)
            self.result = result
            self.offers = OfferBook(result.day, result.ev_agent_ids, result.n_periods)
            self.offers_since = time.monotonic()
            msg = self._message(result, final=False)
            self.pub.publish(msg)
            self._write(result, "_first_round")
            self.get_logger().info(
                f"first round for {result.day} out: waiting up to {self.offer_wait_s:.0f} s "
                "for the EV hosts' firm reserve offers on /ev/reserve_offer"
            )
            return msg
        return self._publish_final(result)

    def _publish_final(self, result: DayAheadResult, note: str = "") -> DayAheadSchedule:
        self.result = result
        msg = self._message(result, final=True)
        self.pub.publish(msg)
        self._write(result)
        self.get_logger().info(f"{PUBLISHED} for {result.day}{note}")
        return msg

    def _replan(self) -> None:
        """Firm FR: re-plan the first round with the offers in (zero for the silent agents)."""
        book, self.offers = self.offers, None
        missing = len(book.agent_ids) - len(book.offered())
        if missing:
            self.get_logger().warning(
                f"no firm offer for {missing} of {len(book.agent_ids)} EV agents within "
                f"{self.offer_wait_s:.0f} s: the TSO counts on no reserve from them"
            )
        result, report = self.planner.replan(dt.date.fromisoformat(book.day), book.offer_kw())
        short = max(report["shortfall_mw"], default=0.0)
        units = "re-committed" if report["recommitted"] else "commitment kept"
        self._publish_final(
            result,
            f" (re-planned with the firm offers of {len(book.offered())} EV agents: shortfall "
            f"up to {short:.3f} MW, {units}, {report['replan_s']:.1f} s)",
        )

    def _message(self, result: DayAheadResult, final: bool) -> DayAheadSchedule:
        msg = DayAheadSchedule()
        for name, value in message_fields(result, self.scenario["name"], final).items():
            setattr(msg, name, value)
        msg.header.stamp = self.get_clock().now().to_msg()
        if self.signer is not None:  # sequence: 0 the first round, 1 the final schedule
            seal(msg, self.signer, DAY_AHEAD, self.round_id, int(final))
        return msg

    def _write(self, result: DayAheadResult, kind: str = "") -> None:
        if self.run_dir is None:
            return
        data = result.to_json_dict()
        suffix = "" if result.day == self.scenario["day"].isoformat() else f"_{result.day}"
        write_json(self.run_dir / f"day_ahead{kind}{suffix}.json", data)
        if not kind:
            plot_day_ahead(data, self.run_dir / "figures")

    def _unauthentic_offer(self, msg: ReserveOffer) -> str:
        """'' if a firm offer is its host's, signed for the first round out, for its own EVs
        (or run.security is off); else the cause."""
        if self.verifier is None:
            return ""
        cause = verify(self.verifier, msg, RESERVE_OFFER, 0, msg.host, self.round_id)
        if not cause and msg.host in self.groups and not set(msg.ev_id) <= self.groups[msg.host]:
            cause = FOREIGN_AGENTS
        return cause

    def _on_offer(self, msg: ReserveOffer) -> None:
        if self.offers is None:
            return  # no first round awaits offers (a latched offer of an earlier round)
        cause = self._unauthentic_offer(msg)
        if cause:
            self.offers_rejected[(msg.host, cause)] += 1
            n = self.offers_rejected[(msg.host, cause)]
            self.get_logger().warning(
                f"rejected the firm offer of host {msg.host!r}: {cause} [{n} so far]; not used"
            )
            return
        why = self.offers.add(
            msg.host, msg.day, int(msg.n_periods), list(msg.ev_id), msg.reserve_kw
        )
        if why:
            self.get_logger().warning(f"ignored the firm offer of host {msg.host!r}: {why}")
            return
        if self.offers.complete:
            self._replan()

    def _on_offer_deadline(self) -> None:
        if self.offers is not None and time.monotonic() - self.offers_since > self.offer_wait_s:
            self._replan()

    # --- callbacks --------------------------------------------------------------------------
    def _on_clock(self, msg: Clock) -> None:
        """At a simulated midnight without a schedule for the new day, solve that day."""
        day = dt.datetime.fromtimestamp(msg.clock.sec, dt.UTC).date()
        if (
            self.result is not None
            and day.isoformat() != self.result.day
            and msg.clock.sec % 86400 == 0
        ):
            self.solve_and_publish(day)

    def _on_solve(
        self, request: SolveDayAhead.Request, response: SolveDayAhead.Response
    ) -> SolveDayAhead.Response:
        try:
            day = dt.date.fromisoformat(request.day) if request.day else self.scenario["day"]
            response.schedule = self.solve_and_publish(day)
            response.success, response.message = True, f"solved {day.isoformat()}"
            if self.firm:
                response.message += " (first round: the re-plan follows on /tso/day_ahead)"
        except (ValueError, RuntimeError) as exc:
            response.success, response.message = False, str(exc)
        return response

    def _on_contingency(
        self, request: SimulateContingency.Request, response: SimulateContingency.Response
    ) -> SimulateContingency.Response:
        if self.result is None:
            response.success, response.message = False, "no day-ahead schedule solved yet"
            return response
        try:
            trace = simulate_schedule_period(
                self.result,
                int(request.period),
                loss_mw=float(request.loss_mw),
                ev_delivery_fraction=float(request.ev_delivery_fraction),
                duration_s=float(request.duration_s),
            )
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        limit = self.result.f0_hz - self.result.max_deviation_hz
        response.success = True
        response.message = (
            f"period {request.period}: nadir {trace.nadir_hz:.4f} Hz at "
            f"{trace.nadir_time_s:.2f} s (limit {limit:.3f} Hz), RoCoF "
            f"{trace.rocof_hz_per_s:.3f} Hz/s"
        )
        response.nadir_hz = float(trace.nadir_hz)
        response.nadir_time_s = float(trace.nadir_time_s)
        response.rocof_hz_per_s = float(trace.rocof_hz_per_s)
        response.nadir_limit_hz = float(self.result.f0_hz - self.result.max_deviation_hz)
        response.rocof_limit_hz_per_s = float(self.result.rocof_limit_hz_per_s)
        response.time_s = np.asarray(trace.time_s, dtype=float)
        response.frequency_hz = np.asarray(trace.frequency_hz, dtype=float)
        return response


def main(args: list[str] | None = None) -> int:
    return spin_node(
        "tso_node",
        TsoNode,
        (ScenarioError, ValueError, RuntimeError),
        args,
        start=lambda node: node.solve_and_publish(node.scenario["day"]),
    )


if __name__ == "__main__":
    sys.exit(main())
