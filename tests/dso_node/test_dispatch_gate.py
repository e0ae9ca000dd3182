"""The DSO's access control of /ev/dispatch (dso_node.dispatch_gate): what it settles, what not."""

from __future__ import annotations

import pytest

from dso_node.dispatch_gate import (
    FOREIGN_EVS,
    MALFORMED,
    UNEXPECTED_HOST,
    UNKNOWN_BUS,
    WRONG_BUS,
    DispatchGate,
    parse_host_groups,
)

pytestmark = pytest.mark.fast

GROUPS = {"ev_host_home": {"ev0000": 18, "ev0001": 18}, "ev_host_office": {"ev0002": 25}}


def _fields(buses: list[int], p: list[float] | None = None) -> dict[str, list]:
    n = len(buses)
    return {
        "bus": buses,
        "connected": [True] * n,
        "p_kw": p if p is not None else [1.0] * n,
        "q_kvar": [0.0] * n,
        "fr_kw": [0.0] * n,
        "fr_scheduled_kw": [0.0] * n,
        "energy_kwh": [10.0] * n,
    }


@pytest.fixture
def gate() -> DispatchGate:
    hosts = ["ev_host_home", "ev_host_office", "outside_host"]
    return DispatchGate(hosts, GROUPS, feeder_buses=range(1, 34))


def test_an_expected_host_with_its_own_evs_is_settled(gate: DispatchGate) -> None:
    assert gate.check("ev_host_home", ["ev0000", "ev0001"], _fields([18, 18])) == ""
    assert gate.check("ev_host_home", ["ev0001"], _fields([18])) == ""  # a subset is fine
    assert gate.n_rejected == 0


@pytest.mark.parametrize(
    ("host", "ids", "buses", "cause"),
    [
        ("intruder", ["ev0000"], [18], UNEXPECTED_HOST),
        ("", ["ev0000"], [18], UNEXPECTED_HOST),
        ("ev_host_home", ["ev0002"], [25], FOREIGN_EVS),  # the office's EV
        ("ev_host_home", ["ev0000", "ev9999"], [18, 18], FOREIGN_EVS),
        ("ev_host_home", ["ev0000"], [5], WRONG_BUS),
        ("ev_host_home", ["ev0000"], [99], UNKNOWN_BUS),
        ("ev_host_home", ["ev0000", "ev0000"], [18, 18], MALFORMED),
        ("outside_host", ["x"], [40], UNKNOWN_BUS),  # unknown group: buses still checked
    ],
)
def test_rejections_name_their_cause(gate, host, ids, buses, cause) -> None:
    assert gate.check(host, ids, _fields(buses)) == cause


def test_malformed_arrays_and_non_finite_values_are_rejected(gate: DispatchGate) -> None:
    short = _fields([18, 18])
    short["p_kw"] = [1.0]
    assert gate.check("ev_host_home", ["ev0000", "ev0001"], short) == MALFORMED
    nan = _fields([18], p=[float("nan")])
    assert gate.check("ev_host_home", ["ev0000"], nan) == MALFORMED


def test_a_host_without_a_known_group_has_its_ev_ids_unchecked(gate: DispatchGate) -> None:
    assert gate.check("outside_host", ["anything"], _fields([13])) == ""


def test_counts_per_host_and_cause_and_throttled_logging(gate: DispatchGate) -> None:
    counts = [gate.reject("intruder", UNEXPECTED_HOST) for _ in range(9)]
    gate.reject("ev_host_home", FOREIGN_EVS)
    assert counts == list(range(1, 10))
    assert [c for c in counts if gate.should_log(c)] == [1, 2, 4, 8]
    assert gate.n_rejected == 10
    summary = gate.summary()
    assert summary["n_rejected"] == 10
    assert {"host": "intruder", "cause": UNEXPECTED_HOST, "count": 9} in summary["by_host"]


def test_host_groups_parameter() -> None:
    assert parse_host_groups("") == {}
    assert parse_host_groups('{"h": {"ev1": 13}}') == {"h": {"ev1": 13}}
    with pytest.raises(ValueError, match="host_groups"):
        parse_host_groups("[1, 2]")


def test_a_stray_publisher_does_not_stand_in_for_a_planned_host() -> None:
    from dso_node.dispatch_gate import hosts_announced

    expected, named = ["ev_host_home", "ev_host_office"], ["ev_host_home", "ev_host_office"]
    assert hosts_announced(expected, named, ["ev_host_office", "ev_host_home"])
    assert not hosts_announced(expected, named, ["ev_host_office", "stray_participant"])
    # a host outside the plan (any node name) is counted
    assert hosts_announced(["fake_host"], [], ["lockstep_peers"])
    assert not hosts_announced(["fake_host"], [], [])


LIMITS = {"ev0000": (7.0, 7.7), "ev0001": (7.0, 7.7), "ev0002": (11.0, 12.0)}


def test_power_must_be_physically_possible_whatever_the_sender() -> None:
    from dso_node.dispatch_gate import OVER_LIMIT, POWER_UNPLUGGED

    gate = DispatchGate(["ev_host_home"], GROUPS, range(1, 34), limits=LIMITS)
    ids = ["ev0000", "ev0001"]
    ok = _fields([18, 18], p=[7.0, -7.0])
    ok["q_kvar"] = [3.0, 0.0]
    assert gate.check("ev_host_home", ids, ok) == ""
    unplugged = _fields([18, 18], p=[0.0, 1.0])
    unplugged["connected"] = [True, False]
    assert gate.check("ev_host_home", ids, unplugged) == POWER_UNPLUGGED
    assert gate.check("ev_host_home", ids, _fields([18, 18], p=[7.01, 0.0])) == OVER_LIMIT
    over_s = _fields([18, 18], p=[7.0, 0.0])
    over_s["q_kvar"] = [3.3, 0.0]  # 7² + 3.3² > 7.7²
    assert gate.check("ev_host_home", ids, over_s) == OVER_LIMIT
    reserve = _fields([18, 18], p=[-6.0, 0.0])
    reserve["fr_kw"] = [1.5, 0.0]  # P - R = -7.5 < -P̄: no room to raise output by R
    assert gate.check("ev_host_home", ids, reserve) == OVER_LIMIT


def _message(keystore, host: str, tick: int, run: str, signer: str | None = None):
    from types import SimpleNamespace

    from tsodso_core.signed import DISPATCH, seal
    from tsodso_core.signing import Signer

    msg = SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0)),
        tick=tick,
        host=host,
        policy_sha256="p",
        ev_id=["ev0000"],
        run_id="",
        payload_sha256="",
        signature="",
        **_fields([18], p=[2.0]),
    )
    key = Signer.from_keystore(keystore, signer or host)
    seal(msg, key, DISPATCH, run, tick)
    return msg


def test_signed_mode_settles_only_the_hosts_own_signature_for_this_run_and_tick(tmp_path) -> None:
    from tsodso_core.signing import (
        DIGEST_MISMATCH,
        NOT_OPEN,
        OTHER_RUN,
        UNSIGNED,
        WRONG_KEY,
        Verifier,
        init_keystore,
        new_run_id,
    )

    keys = tmp_path / "keys"
    init_keystore(keys, ["ev_host_home", "ev_host_office", "rogue"])
    gate = DispatchGate(
        ["ev_host_home"], GROUPS, range(1, 34), LIMITS, verifier=Verifier.from_keystore(keys)
    )
    run = new_run_id()
    assert gate.check_message(_message(keys, "ev_host_home", 3, run), run, 3) == ""
    forged = _message(keys, "ev_host_home", 3, run, signer="rogue")  # copies name, ids, bus
    assert gate.check_message(forged, run, 3) == WRONG_KEY
    assert gate.check_message(_message(keys, "ev_host_home", 4, run), run, 3) == NOT_OPEN
    assert gate.check_message(_message(keys, "ev_host_home", 2, run), run, 3) == NOT_OPEN
    replay = _message(keys, "ev_host_home", 3, new_run_id())  # recorded in another run
    assert gate.check_message(replay, run, 3) == OTHER_RUN
    tampered = _message(keys, "ev_host_home", 3, run)
    tampered.p_kw = [-2.0]
    assert gate.check_message(tampered, run, 3) == DIGEST_MISMATCH
    unsigned = _message(keys, "ev_host_home", 3, run)
    unsigned.signature = ""
    assert gate.check_message(unsigned, run, 3) == UNSIGNED
    # Without a verifier (run.security: off) names decide, as before.
    open_gate = DispatchGate(["ev_host_home"], GROUPS, range(1, 34), LIMITS)
    assert open_gate.check_message(forged, "", 3) == ""
