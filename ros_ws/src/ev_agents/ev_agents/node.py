"""An EV host node: the EVs of some charging-station groups, acting in lockstep with the DSO.

On ``/clock`` (start of tick t) it observes, acts for all its EVs in one batch with the live
policy and publishes ``/ev/dispatch``; on ``/dso/grid_state`` of tick t it settles rewards,
advances energies, appends ``ev.csv`` and saves its state (a restarted host resumes from it and
rejoins at the current tick). ``~/load_policy`` and the ``policy_path`` parameter swap the policy
between ticks; a refused file leaves the old one running. Domain logic: :mod:`ev_agents.host`.

With ``run.security: signed`` the host waits for the DSO's signed nonce on ``/dso/run``, signs
each dispatch with its own key, settles only GridStates the DSO signed, checks that the dispatch
the DSO settled in its name is its own (``ev.csv``'s ``dispatch_settled`` is -1 where it is not),
and swaps its policy only on a ``~/load_policy`` request the operator signed (the parameter is
then refused: ``ros2 param set`` carries no signature).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from dso_node.day import tso_price_gbp_per_kwh
from ev_agents.dispatch import Dispatch, RewardBreakdown
from ev_agents.host import (
    EV_COLUMNS,
    HOST_TIMING_COLUMNS,
    EvHost,
    HostSchedule,
    PolicyRefusedError,
    load_checked_policy,
)
from ev_agents.network import set_torch_threads
from tsodso_core.clock import tick_of
from tsodso_core.ros import (
    KEYSTORE_PARAMETER,
    QOS_LATCHED,
    QOS_SETTLED,
    QOS_STREAM,
    Bounds,
    NodeFinished,
    declare_parameters,
    spin_node,
)
from tsodso_core.runfolder import CsvAppender, csv_cells, write_json
from tsodso_core.scenario import ScenarioError, firm_fr, load_scenario
from tsodso_core.signed import (
    DAY_AHEAD,
    DISPATCH,
    GRID_STATE,
    LOAD_POLICY,
    RESERVE_OFFER,
    RUN,
    dispatch_digest,
    load_policy_digest,
    seal,
    verify,
)
from tsodso_core.signing import OPERATOR, Envelope, Signer, Verifier, load_party
from tsodso_msgs.msg import DayAheadSchedule, EvDispatch, GridState, ReserveOffer, RunAnnouncement
from tsodso_msgs.srv import LoadPolicy

PARAMETERS = {
    "scenario": (ParameterType.PARAMETER_STRING, "", "resolved scenario YAML of the run"),
    "run_dir": (ParameterType.PARAMETER_STRING, "", "run folder for ev.csv and host state"),
    "stations": (
        ParameterType.PARAMETER_STRING,
        "",
        "comma-separated charging-station groups whose EVs this host runs",
    ),
    "ev_ids": (
        ParameterType.PARAMETER_STRING,
        "",
        "comma-separated EV ids to run (a subset of the stations' EVs; '' = all)",
    ),
    "policy_path": (
        ParameterType.PARAMETER_STRING,
        "rule:price_following",
        "live policy: rule:<uncoordinated|price_following> or a checkpoint "
        "inside policy_dir; setting it swaps the policy from the next tick",
    ),
    "policy_dir": (
        ParameterType.PARAMETER_STRING,
        "policies",
        "the only folder policy checkpoints may be loaded from",
    ),
    "keystore": KEYSTORE_PARAMETER,
    "torch_threads": (
        ParameterType.PARAMETER_INTEGER,
        0,
        "torch intra-op threads for the policy (0 = $TSODSO_TORCH_THREADS or 1, best on small "
        "machines)",
        Bounds(0),
    ),
}
# The one parameter a host reacts to while running (a policy swap); the others are read-only.
LIVE_PARAMETERS = ("policy_path",)
DSO = "dso_node"  # the party whose nonce and settlements a host trusts
TSO = "tso_node"  # the party whose day-ahead schedule a host trusts
LOAD_POLICY_MAX_AGE_S = 120.0  # a signed ~/load_policy request older than this is refused


class EvHostNode(Node):
    """Thin ROS wrapper of :class:`ev_agents.host.EvHost`."""

    # Exit (code 0) once the day's last tick is settled and written, so that the launcher,
    # which waits for the hosts after the DSO's last tick, never stops one before its last row.
    EXIT_AFTER_DAY = True
    # /dso/grid_state with the DSO's history of the day: a host that (re)joins, after a
    # restart or a cut link, gets every settlement it missed, in order (see _on_grid_state).
    GRID_STATE_QOS = QOS_SETTLED
    # Longest wall time to wait for the settlement of a dispatched tick once the DSO's /clock
    # is two ticks further: after it, that tick counts as idle (the settlement is lost).
    RESYNC_S = 3.0

    def __init__(self) -> None:
        super().__init__("ev_host")
        p = declare_parameters(self, PARAMETERS, live=LIVE_PARAMETERS)
        self.scenario = load_scenario(p["scenario"])
        self.stations = [s.strip() for s in p["stations"].split(",") if s.strip()]
        self.ev_id_filter = [e.strip() for e in p["ev_ids"].split(",") if e.strip()]
        self.host = EvHost(self.scenario, self.stations, self.get_name(), self.ev_id_filter)
        self.policy_dir = Path(p["policy_dir"])
        set_torch_threads(int(p["torch_threads"]))
        self.policy, self.policy_sha = load_checked_policy(
            p["policy_path"], self.policy_dir, self.host.ev_ids
        )
        self.policy_spec = p["policy_path"]
        self.pending_policy: tuple[object, str, str] | None = None
        self._syncing_parameter = False
        self.run_dir = Path(p["run_dir"]) if p["run_dir"] else None
        self.state_path = None
        if self.run_dir is not None:
            (self.run_dir / "hosts").mkdir(parents=True, exist_ok=True)
            self.state_path = self.run_dir / "hosts" / f"{self.get_name()}.json"
            self.ev_csv = CsvAppender(self.run_dir / "ev.csv", EV_COLUMNS)
            self.timing_csv = CsvAppender(
                self.run_dir / "hosts" / f"{self.get_name()}.timing.csv", HOST_TIMING_COLUMNS
            )
            if self.state_path.exists():
                self._resume(json.loads(self.state_path.read_text()))
        self.generator = torch.Generator().manual_seed(int(self.scenario["seed"]))
        self.need_tso = bool(self.scenario["tso"]["enabled"])
        self.signer: Signer | None = None
        self.verifier: Verifier | None = None
        self.run_id: str | None = None  # the DSO's nonce (run.security: signed)
        self.waiting_prices: tuple[np.ndarray | None] | None = None  # ready once run_id is in
        self.sent_sha256 = ""  # payload digest of the dispatch awaiting settlement
        self.load_policy_ns = 0  # issued_at_ns of the last signed swap obeyed
        if self.scenario["run"]["security"] == "signed":
            self.signer, self.verifier = load_party(p["keystore"], self.get_name())
        self.ready = False
        self.pub = None
        self.offer_pub = None  # /ev/reserve_offer, created on the first first-round schedule
        self.deferred: tuple[int, Time] | None = None
        self.deferred_since = 0.0  # wall time of the first deferred /clock of this wait
        self.idle_run = 0  # ticks settled idle since the host last dispatched a settled tick
        self.act_stamps_s = (np.nan, np.nan, np.nan)  # of the tick awaiting settlement
        self.create_subscription(DayAheadSchedule, "/tso/day_ahead", self._on_schedule, QOS_LATCHED)
        self.create_subscription(Clock, "/clock", self._on_clock, QOS_STREAM)
        self.create_subscription(
            GridState, "/dso/grid_state", self._on_grid_state, self.GRID_STATE_QOS
        )
        self.create_service(LoadPolicy, "~/load_policy", self._on_load_policy)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self.signer is not None:
            self.create_subscription(RunAnnouncement, "/dso/run", self._on_run, QOS_LATCHED)
        if not self.need_tso:
            self._become_ready(None)

    # --- start-up ---------------------------------------------------------------------------
    def _resume(self, state: dict) -> None:
        """Continue a dead host's day: its energies, its last rows, the policy live then."""
        self.host.restore(state)
        self._append_unwritten(state.get("rows") or [])
        spec = state.get("policy_path", self.policy_spec)
        if spec != self.policy_spec:
            try:
                self.policy, self.policy_sha = load_checked_policy(
                    spec, self.policy_dir, self.host.ev_ids
                )
                self.policy_spec = spec
                self._syncing_parameter = True  # the parameter follows, as after a swap
                try:
                    self.set_parameters([Parameter("policy_path", value=spec)])
                finally:
                    self._syncing_parameter = False
            except PolicyRefusedError as exc:
                self.get_logger().warning(
                    f"the policy live before the restart is refused ({exc}); "
                    f"running {self.policy_spec}"
                )
        self.get_logger().info(
            f"resumed from {self.state_path} at tick {self.host.tick} with "
            f"policy {self.policy_sha[:12]}"
        )

    def _append_unwritten(self, rows: list[list]) -> None:
        """Append the saved state's rows of its last tick unless ev.csv already holds them (the
        previous process died after saving its state, before appending its rows)."""
        if not rows:
            return
        tick, ev_id = str(rows[0][0]), str(rows[0][EV_COLUMNS.index("ev_id")])
        with (self.run_dir / "ev.csv").open(newline="") as f:
            if any(r["tick"] == tick and r["ev_id"] == ev_id for r in csv.DictReader(f)):
                return
        self.ev_csv.write_rows(rows)
        self.get_logger().warning(
            f"appended the ev.csv rows of tick {tick} that the previous process had not written"
        )

    def _on_schedule(self, msg: DayAheadSchedule) -> None:
        if msg.day != self.host.day.isoformat() or not self.need_tso:
            why = f"this host runs {self.host.day}" if self.need_tso else "the TSO is disabled"
            self.get_logger().warning(
                f"ignored a /tso/day_ahead for {msg.day or '(no day)'} (scenario "
                f"{msg.scenario!r}): {why}",
                throttle_duration_sec=10.0,
            )
            return
        if self.verifier is not None:
            seq = int(not msg.first_round)
            cause = verify(self.verifier, msg, DAY_AHEAD, seq, TSO, msg.run_id)
            if cause:
                self.get_logger().error(
                    f"ignored a /tso/day_ahead for {msg.day}: not signed by {TSO} ({cause})"
                )
                return
        schedule = HostSchedule.from_message(
            list(msg.ev_agent_ids),
            int(msg.n_periods),
            msg.fr_price_gbp_per_mw_h,
            msg.ev_reserve_kw,
            self.host.ev_ids,
        )
        if msg.first_round:  # firm FR: offer what the EVs can hold, then wait for the final
            self._offer(msg, schedule)
            return
        self.host.set_schedule(schedule)
        prices = tso_price_gbp_per_kwh(
            np.asarray(msg.lmp_gbp_per_mwh),
            len(msg.bus_names),
            int(msg.dso_bus_index),
            self.host.n_ticks,
        )
        if not self.ready:
            self._become_ready(prices)

    def _offer(self, msg: DayAheadSchedule, first_round: HostSchedule) -> None:
        """Answer a first-round schedule on /ev/reserve_offer with R̂ of its R̃ (firm FR)."""
        if not firm_fr(self.host.scenario):
            self.get_logger().warning(
                f"a first-round /tso/day_ahead for {msg.day} asks for firm offers, but this "
                "host runs ev.fr_delivery=priced: waiting for the final schedule"
            )
            return
        offer_kw = self.host.firm_offer_kw(first_round)
        out = ReserveOffer(host=self.get_name(), day=msg.day, ev_id=list(self.host.ev_ids))
        out.header.stamp = self.get_clock().now().to_msg()
        out.n_periods = int(offer_kw.shape[0])
        out.reserve_kw = np.ascontiguousarray(offer_kw, dtype=float).ravel()
        if self.signer is not None:  # for the first round it answers (its run id)
            seal(out, self.signer, RESERVE_OFFER, msg.run_id, 0)
        if self.offer_pub is None:
            self.offer_pub = self.create_publisher(ReserveOffer, "/ev/reserve_offer", QOS_LATCHED)
        self.offer_pub.publish(out)
        asked = float(first_round.fr_scheduled_kw[: offer_kw.shape[0]].sum())
        self.get_logger().info(
            f"offered the TSO firm reserve for {self.host.n} EVs: {offer_kw.sum():.1f} of the "
            f"{asked:.1f} kW·ticks scheduled in its first round"
        )

    def _on_run(self, msg: RunAnnouncement) -> None:
        """The DSO's nonce of the run: every dispatch is signed for it (run.security: signed)."""
        cause = verify(self.verifier, msg, RUN, 0, msg.sender, msg.run_id)
        if msg.sender != DSO or cause or msg.day not in ("", self.host.day.isoformat()):
            why = cause or (f"sender {msg.sender!r}" if msg.sender != DSO else f"day {msg.day}")
            self.get_logger().warning(f"ignored a /dso/run announcement: {why}")
            return
        if msg.run_id != self.run_id:
            self.run_id = msg.run_id
            self.get_logger().info(f"signing for run {msg.run_id[:12]} of {DSO}")
        if self.waiting_prices is not None:
            (prices,) = self.waiting_prices
            self.waiting_prices = None
            self._become_ready(prices)

    def _become_ready(self, prices: np.ndarray | None) -> None:
        """Observe tick 0 and only then announce /ev/dispatch (the DSO waits for it); a signing
        host also waits for the DSO's nonce."""
        if self.signer is not None and self.run_id is None:
            self.waiting_prices = (prices,)
            return
        self.host.start(prices)
        self._day_prices = prices
        self._prime(self.policy)
        if self.pub is None:
            self.pub = self.create_publisher(EvDispatch, "/ev/dispatch", QOS_STREAM)
        self.ready = True
        self.get_logger().info(
            f"ready: {self.host.n} EVs at buses "
            f"{sorted(set(self.host.bus.tolist()))}, policy {self.policy_sha[:12]}"
        )

    def _prime(self, policy: object) -> None:
        if self._day_prices is not None and hasattr(policy, "set_day_prices"):
            policy.set_day_prices(self._day_prices)

    # --- the tick ---------------------------------------------------------------------------
    def _tick_of(self, stamp_sec: int) -> int:
        return tick_of(stamp_sec, self.host.day)

    def _on_clock(self, msg: Clock) -> None:
        if not self.ready:
            return
        tick = self._tick_of(msg.clock.sec)
        if not 0 <= tick < self.host.n_ticks or tick < self.host.tick:
            return
        if self.host.pending is None:
            self._act(tick, msg.clock)
            return
        if tick == self.host.tick:
            return  # the DSO repeated /clock of a tick already dispatched
        # /clock of a later tick while ours is unsettled: /dso/grid_state of our tick overtook
        # (separate topics) or is resent after a link came back. Act once it is settled.
        if self.deferred is None:
            self.deferred_since = time.monotonic()
        if self.deferred is None or tick > self.deferred[0]:
            self.deferred = (tick, msg.clock)
        waited = time.monotonic() - self.deferred_since
        if tick >= self.host.tick + 2 and waited > self.RESYNC_S:
            self.get_logger().warning(
                f"no settlement of tick {self.host.tick} within {self.RESYNC_S} s while the "
                f"DSO is at tick {tick}: counting it idle, as the DSO did if it had no dispatch"
            )
            self.deferred = None
            self._act(tick, msg.clock)

    def _write(
        self,
        tick: int,
        d: Dispatch,
        rw: RewardBreakdown,
        energy: np.ndarray,
        settled: bool,
        prices_known: bool = True,
    ) -> None:
        """Save the host's state with the tick's ev.csv rows, then append the rows.

        The state goes first and carries the rows: a host killed between the two writes resumes
        with the rows still to append (``_append_unwritten``), never with them written twice
        and the tick settled again (seen once: a killed host's tick in ev.csv twice)."""
        if self.run_dir is None:
            return
        rows = csv_cells(
            self.host.rows(tick, d, rw, energy, self.policy_sha, settled, prices_known)
        )
        state = {**self.host.state(), "policy_path": self.policy_spec, "rows": rows}
        write_json(self.state_path, state, indent=None)
        self.ev_csv.write_rows(rows)

    def _act(self, tick: int, stamp: Time) -> None:
        started_s = time.monotonic()
        if tick > self.host.tick:
            skipped = self.host.idle_until(tick)
            for row in skipped:
                self._write(*row, settled=False, prices_known=False)
            self.idle_run += len(skipped)
        if self.idle_run:
            self.get_logger().warning(f"rejoined at tick {tick}: {self.idle_run} ticks idle")
            self.idle_run = 0
        if self.pending_policy is not None:
            self.policy, self.policy_sha, self.policy_spec = self.pending_policy
            self.pending_policy = None
            self.get_logger().info(f"tick {tick}: policy {self.policy_sha[:12]} is live")
        d = self._dispatch_for_tick(tick)
        decided_s = time.monotonic()
        h = self.host
        out = EvDispatch(
            tick=tick,
            host=self.get_name(),
            policy_sha256=self.policy_sha,
            ev_id=h.ev_ids,
            bus=[int(b) for b in h.bus],
            connected=[bool(c) for c in d.connected],
        )
        out.header.stamp = stamp
        out.p_kw, out.q_kvar, out.fr_kw = d.p_kw, d.q_kvar, d.fr_kw
        out.fr_scheduled_kw = d.fr_scheduled_kw
        out.energy_kwh = h.fleet_day.energy_kwh.copy()
        if self.signer is not None:
            self.sent_sha256 = seal(out, self.signer, DISPATCH, self.run_id, tick)
        else:
            self.sent_sha256 = dispatch_digest(out)
        self.pub.publish(out)
        self.act_stamps_s = (started_s, decided_s, time.monotonic())

    def _dispatch_for_tick(self, tick: int) -> Dispatch:
        """The live policy's mapped actions of this tick (a learning host samples instead)."""
        return self.host.act(self.policy, self.generator)

    def _on_settled(self, tick: int, d: Dispatch, rw: RewardBreakdown) -> None:
        """Hook after a tick is settled (a learning host records the reward here)."""

    def _on_grid_state(self, msg: GridState) -> None:
        """Settle the current tick as the DSO did: with our dispatch if it was in the OPF
        (``settled_hosts``), else idle. A state of a tick already settled (resent, or the
        DSO's history replayed on rejoining) is never settled twice; one of a later tick
        waits, since the current one's is on its way or lost (then /clock resynchronises)."""
        tick = int(msg.tick)
        if not self.ready or tick != self.host.tick or tick >= self.host.n_ticks:
            return
        if self._tick_of(msg.header.stamp.sec) != tick:
            return  # a settlement of another day (an earlier training episode)
        if self.verifier is not None:
            cause = verify(self.verifier, msg, GRID_STATE, tick, DSO, self.run_id or "")
            if cause:
                self.get_logger().error(
                    f"tick {tick}: ignored a /dso/grid_state not signed by {DSO} for this run "
                    f"({cause}); waiting for the DSO's",
                    throttle_duration_sec=2.0,
                )
                return
        settle_s = time.monotonic()
        mine = self.get_name() in msg.settled_hosts
        settled = self.host.pending is not None and mine
        if settled:
            d, rw, energy = self.host.settle(
                msg.p_lmp_gbp_per_kwh, msg.q_lmp_gbp_per_kvarh, msg.voltage_pu
            )
            self._on_settled(tick, d, rw)
            settled = self._settled_mark(tick, msg)
        else:
            if mine:  # settled a dispatch this host no longer holds (it died before settling)
                self.get_logger().warning(
                    f"tick {tick}: the DSO settled a dispatch of this host that a restart lost;"
                    " its EVs are counted idle here"
                )
            d, rw, energy = self.host.settle_idle(
                msg.p_lmp_gbp_per_kwh, msg.q_lmp_gbp_per_kvarh, msg.voltage_pu
            )
            self.get_logger().warning(
                f"tick {tick}: the DSO settled this host's EVs idle (no dispatch by its deadline)",
                throttle_duration_sec=2.0,
            )
        self.idle_run += settled == 0
        self._write(tick, d, rw, energy, settled)
        if self.run_dir is not None:  # an idle tick has no stamps of acting
            acted = self.act_stamps_s if settled else (np.nan, np.nan, np.nan)
            self.timing_csv.write_rows([(tick, *acted, settle_s, time.monotonic())])
        if self.deferred is not None and self.deferred[0] < self.host.tick:
            self.deferred = None  # a /clock of a tick settled meanwhile
        if self.deferred is not None and self.deferred[0] == self.host.tick:
            deferred_tick, stamp = self.deferred
            self.deferred = None
            self._act(deferred_tick, stamp)
        if self.EXIT_AFTER_DAY and tick == self.host.n_ticks - 1:
            self.get_logger().info(f"day settled ({self.host.n_ticks} ticks): exiting")
            raise NodeFinished

    def _settled_mark(self, tick: int, msg: GridState) -> int:
        """ev.csv's dispatch_settled of a tick the DSO settled in this host's name: 1 if the
        dispatch it settled is this host's own (by payload digest), else -1, said loudly:
        the EVs did what this host told them, the DSO's books hold another's dispatch."""
        digests = list(msg.settled_dispatch_sha256)
        if not digests:
            return 1  # a DSO that reports no digests (nothing to compare)
        theirs = digests[list(msg.settled_hosts).index(self.get_name())]
        if theirs == self.sent_sha256:
            return 1
        self.get_logger().error(
            f"tick {tick}: the DSO settled a dispatch in this host's name that is not its own "
            f"(settled {theirs[:12]}, sent {self.sent_sha256[:12]}): another participant speaks "
            "for this host (set run.security: signed); ev.csv marks the tick dispatch_settled -1"
        )
        return -1

    # --- policy swap ------------------------------------------------------------------------
    def _swap(self, spec: str) -> tuple[bool, str, str]:
        try:
            policy, sha = load_checked_policy(spec, self.policy_dir, self.host.ev_ids)
        except PolicyRefusedError as exc:
            return False, f"refused, the old policy keeps running: {exc}", self.policy_sha
        self._prime(policy)
        self.pending_policy = (policy, sha, spec)
        live_at = self.host.tick + (self.host.pending is not None)
        return True, f"policy {sha[:12]} goes live at tick {live_at}", sha

    def _operator_refusal(self, request: LoadPolicy.Request) -> str:
        """'' if a ~/load_policy request may be obeyed, else why not (run.security: signed:
        the operator's signature over this host and path, issued within the last
        LOAD_POLICY_MAX_AGE_S and after the last request obeyed)."""
        if self.verifier is None:
            return ""
        if request.signer != OPERATOR:
            return (
                f"run.security is signed: only '{OPERATOR}' may swap the policy "
                "(scripts/load-policy)"
            )
        env = Envelope(
            LOAD_POLICY,
            self.get_name(),
            int(request.issued_at_ns),
            request.signer,
            request.payload_sha256,
            request.signature,
        )
        cause = self.verifier.check(
            env, load_policy_digest(self.get_name(), request.path), self.get_name()
        )
        if cause:
            return (
                f"run.security is signed: the request is {cause} (make it with scripts/load-policy)"
            )
        age_s = (time.time_ns() - int(request.issued_at_ns)) / 1e9
        if (
            int(request.issued_at_ns) <= self.load_policy_ns
            or not -5.0 <= age_s <= LOAD_POLICY_MAX_AGE_S
        ):
            return f"run.security is signed: the request was issued {age_s:.0f} s ago or replayed"
        return ""

    def _on_load_policy(
        self, request: LoadPolicy.Request, response: LoadPolicy.Response
    ) -> LoadPolicy.Response:
        refusal = self._operator_refusal(request)
        if refusal:
            response.success, response.policy_sha256 = False, self.policy_sha
            response.message = f"refused, the old policy keeps running: {refusal}"
            self.get_logger().warning(response.message)
            return response
        response.success, response.message, response.policy_sha256 = self._swap(request.path)
        if response.success and self.verifier is not None:
            self.load_policy_ns = int(request.issued_at_ns)
        self.get_logger().info(response.message)
        if response.success:  # keep the parameter telling the truth (without a second load)
            self._syncing_parameter = True
            try:
                self.set_parameters([Parameter("policy_path", value=request.path)])
            finally:
                self._syncing_parameter = False
        return response

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Swap the policy on a new ``policy_path`` (rclpy already refused the read-only ones)."""
        if self._syncing_parameter:
            return SetParametersResult(successful=True)
        for param in params:
            if param.name == "policy_path" and self.verifier is not None:
                reason = (
                    "run.security is signed: a parameter carries no signature; swap the policy "
                    "with a signed ~/load_policy request (scripts/load-policy)"
                )
                return SetParametersResult(successful=False, reason=reason)
            if param.name == "policy_path":
                ok, message, _ = self._swap(str(param.value))
                self.get_logger().info(message)
                if not ok:
                    return SetParametersResult(successful=False, reason=message)
        return SetParametersResult(successful=True)


def main(args: list[str] | None = None) -> int:
    return spin_node("ev_host", EvHostNode, (ScenarioError, PolicyRefusedError, ValueError), args)


if __name__ == "__main__":
    sys.exit(main())
