"""The TSO node: solves the day-ahead FC-UC and publishes it latched on ``/tso/day_ahead``.

At start (and whenever ``/clock`` crosses into a day that has no schedule yet) it solves the
scenario's day with :mod:`tso_node.day_ahead`, writes ``day_ahead.json`` and figures into the run
folder, and publishes the schedule (reliable, transient_local, depth 1, so late joiners get it).
Services: ``/tso/solve_day_ahead`` (re-solve a day) and ``/tso/simulate_contingency`` (post-fault
frequency of one period). Domain logic lives in the pure modules; this file only moves data.
"""

from __future__ import annotations

import datetime as dt
import sys
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from tso_node.day_ahead import DayAheadPlanner, message_fields, summary_lines
from tso_node.fcuc import DayAheadResult
from tso_node.figures import plot_day_ahead
from tso_node.frequency import simulate_schedule_period
from tsodso_core.ros import QOS_LATCHED, QOS_STREAM, declare_parameters, spin_node
from tsodso_core.runfolder import write_json
from tsodso_core.scenario import ScenarioError, load_scenario
from tsodso_msgs.msg import DayAheadSchedule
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
    ),
    "mip_gap": (
        ParameterType.PARAMETER_DOUBLE,
        -1.0,
        "relative MIP gap (negative = the scenario's tso.mip_gap)",
    ),
}
PUBLISHED = "published /tso/day_ahead"  # the launcher starts the DSO on this log line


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
        self.run_dir = Path(p["run_dir"]) if p["run_dir"] else None
        self.result: DayAheadResult | None = None
        self.pub = self.create_publisher(DayAheadSchedule, "/tso/day_ahead", QOS_LATCHED)
        self.create_service(SolveDayAhead, "/tso/solve_day_ahead", self._on_solve)
        self.create_service(SimulateContingency, "/tso/simulate_contingency", self._on_contingency)
        self.create_subscription(Clock, "/clock", self._on_clock, QOS_STREAM)

    # --- solving and publishing -------------------------------------------------------------
    def solve_and_publish(self, day: dt.date) -> DayAheadSchedule:
        self.get_logger().info(f"solving the day-ahead FC-UC for {day.isoformat()} ...")
        result = self.planner.solve(day)
        self.result = result
        msg = self._message(result)
        self.pub.publish(msg)
        for line in summary_lines(result):
            self.get_logger().info(line)
        self._write(result)
        self.get_logger().info(f"{PUBLISHED} for {result.day}")
        return msg

    def _message(self, result: DayAheadResult) -> DayAheadSchedule:
        msg = DayAheadSchedule()
        for name, value in message_fields(result, self.scenario["name"]).items():
            setattr(msg, name, value)
        msg.header.stamp = self.get_clock().now().to_msg()
        return msg

    def _write(self, result: DayAheadResult) -> None:
        if self.run_dir is None:
            return
        data = result.to_json_dict()
        suffix = "" if result.day == self.scenario["day"].isoformat() else f"_{result.day}"
        write_json(self.run_dir / f"day_ahead{suffix}.json", data)
        plot_day_ahead(data, self.run_dir / "figures")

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
