"""The payload digests of the graph's signed messages, and sealing/reading their envelopes.

Pure (no rclpy): the functions take the generated message objects (or anything with the same
fields), so a sender's and a receiver's digest are computed by one function. Each digest lists
the fields it covers in a fixed order (:func:`tsodso_core.signing.payload_digest`); a field not
listed is not protected (the counters and solver diagnostics of ``GridState``, for instance).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from tsodso_core.signing import Envelope, Signer, Verifier, payload_digest

DISPATCH = "dispatch"
GRID_STATE = "grid_state"
RUN = "run"
RESERVE_OFFER = "reserve_offer"
DAY_AHEAD = "day_ahead"
POLICY = "policy"
UPLOAD = "upload"
LAPG_REPORT = "lapg_report"
LOAD_POLICY = "load_policy"


def _stamp(msg: Any) -> list[tuple[str, Any]]:
    return [("n", msg.header.stamp.sec), ("n", msg.header.stamp.nanosec)]


def dispatch_digest(m: Any) -> str:
    """An EvDispatch: its tick, sender, policy, stamp and every per-EV array."""
    return payload_digest(
        [
            ("n", m.tick),
            ("s", m.host),
            ("s", m.policy_sha256),
            *_stamp(m),
            ("S", m.ev_id),
            ("i", m.bus),
            ("b", m.connected),
            ("f", m.p_kw),
            ("f", m.q_kvar),
            ("f", m.fr_kw),
            ("f", m.fr_scheduled_kw),
            ("f", m.energy_kwh),
        ]
    )


def grid_state_digest(m: Any) -> str:
    """A GridState: what a host settles on (tick, prices, whose dispatch was settled)."""
    return payload_digest(
        [
            ("n", m.tick),
            ("n", m.n_ticks),
            *_stamp(m),
            ("s", m.feeder),
            ("i", m.bus),
            ("f", m.p_lmp_gbp_per_kwh),
            ("f", m.q_lmp_gbp_per_kvarh),
            ("f", m.voltage_pu),
            ("x", m.substation_price_gbp_per_kwh),
            ("S", m.settled_hosts),
            ("S", m.settled_dispatch_sha256),
            ("n", m.n_dispatch_rejected),
        ]
    )


def run_digest(m: Any) -> str:
    """A RunAnnouncement: the day and the nonce."""
    return payload_digest([("s", m.day), ("s", m.run_id)])


def reserve_offer_digest(m: Any) -> str:
    """A ReserveOffer: the host's firm reserve for the day, per period and EV."""
    return payload_digest(
        [
            ("s", m.host),
            ("s", m.day),
            ("n", m.n_periods),
            *_stamp(m),
            ("S", m.ev_id),
            ("f", m.reserve_kw),
        ]
    )


def day_ahead_digest(m: Any) -> str:
    """A DayAheadSchedule: what the DSO and the hosts run on (prices, R̃, the round)."""
    return payload_digest(
        [
            ("s", m.scenario),
            ("s", m.day),
            ("x", m.period_s),
            ("n", m.n_periods),
            ("b", [m.first_round]),
            ("S", m.bus_names),
            ("f", m.lmp_gbp_per_mwh),
            ("n", m.dso_bus_index),
            ("f", m.fr_price_gbp_per_mw_h),
            ("S", m.ev_agent_ids),
            ("f", m.ev_reserve_kw),
            ("f", m.ev_reserve_mw),
        ]
    )


def policy_digest(m: Any) -> str:
    """A PolicyParameters: θ^k, its normalisation and the selection rule's settings."""
    return payload_digest(
        [
            ("n", m.iteration),
            ("n", m.n_iterations),
            ("s", m.algo),
            ("s", m.day),
            ("n", m.seed),
            ("s", m.policy_sha256),
            ("S", m.tensor_names),
            ("i", m.tensor_ndim),
            ("i", m.tensor_shape),
            ("f", m.parameters),
            ("f", m.obs_norm_mean),
            ("f", m.obs_norm_var),
            ("x", m.obs_norm_count),
            ("x", m.selection_threshold),
            ("n", m.max_staleness),
        ]
    )


def upload_digest(m: Any) -> str:
    """An UploadInnovation request: one agent's innovation."""
    return payload_digest(
        [
            ("s", m.host),
            ("s", m.agent_id),
            ("n", m.iteration),
            ("f", m.innovation),
            ("x", m.innovation_sq_norm),
            ("n", m.n_samples),
            ("b", [m.forced]),
        ]
    )


def lapg_report_digest(m: Any) -> str:
    """A LapgReport: who uploaded or skipped, the observation moments and the step's KL sums
    (they set the actor's rate under train.target_kl)."""
    return payload_digest(
        [
            ("s", m.host),
            ("n", m.iteration),
            ("S", m.uploaded_agent_ids),
            ("S", m.forced_agent_ids),
            ("S", m.skipped_agent_ids),
            ("n", m.upload_bytes),
            ("x", m.obs_count),
            ("f", m.obs_mean),
            ("f", m.obs_var),
            ("x", m.episode_reward_gbp),
            ("n", int(m.step_measured)),
            ("x", m.step_kl_sum),
            ("n", m.step_n_clipped),
            ("n", m.step_n_decisions),
        ]
    )


def load_policy_digest(host: str, path: str) -> str:
    """A LoadPolicy request: which host is to run which checkpoint."""
    return payload_digest([("s", host), ("s", path)])


# The payload digest of each kind of message (a LoadPolicy request is digested by its fields)
DIGEST_OF: dict[str, Callable[[Any], str]] = {
    DISPATCH: dispatch_digest,
    GRID_STATE: grid_state_digest,
    RUN: run_digest,
    RESERVE_OFFER: reserve_offer_digest,
    DAY_AHEAD: day_ahead_digest,
    POLICY: policy_digest,
    UPLOAD: upload_digest,
    LAPG_REPORT: lapg_report_digest,
}


def seal(msg: Any, signer: Signer, kind: str, run_id: str, seq: int) -> str:
    """Fill ``msg``'s run_id, payload_sha256 (its kind's digest) and signature; returns the
    digest."""
    msg.run_id = run_id
    msg.payload_sha256 = DIGEST_OF[kind](msg)
    msg.signature = signer.sign(kind, run_id, seq, msg.payload_sha256)
    return msg.payload_sha256


def envelope_of(msg: Any, kind: str, seq: int, sender: str) -> Envelope:
    """The envelope a received ``msg`` claims (its sender and sequence named by the caller)."""
    return Envelope(kind, msg.run_id, int(seq), sender, msg.payload_sha256, msg.signature)


def verify(
    verifier: Verifier, msg: Any, kind: str, seq: int, sender: str, run_id: str | Sequence[str]
) -> str:
    """'' if ``msg`` is ``sender``'s signature of its payload as ``kind`` number ``seq`` for
    ``run_id``, else the cause (tsodso_core.signing)."""
    return verifier.check(envelope_of(msg, kind, seq, sender), DIGEST_OF[kind](msg), run_id)
