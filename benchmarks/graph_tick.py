"""Benchmark: tick latency of the live ROS graph in fast pacing, and where the time goes.

A tick's latency is the DSO's wall time from publishing ``/clock`` of tick t to publishing
``/dso/grid_state`` of t: every expected host's dispatch gathered, the DistFlow OPF solved, the
state published. Each case launches the real graph (``scripts/run``: TSO, DSO, one EV host per
station group, real DDS on localhost in a ROS domain of its own) for one whole December day and
reads the stamps the nodes write (``timing.csv`` and ``dispatch_timing.csv`` of the DSO,
``hosts/<host>.timing.csv``: ``time.monotonic()``, one clock for every process of the machine).
Tick 0 (start-up: first messages, first solve) is left out.

Cases (targets from issue 10):

* ``120ev_2hosts``: the 33-bus default scenario, 120 EVs on two hosts; target median ≤ 15 ms;
* ``700ev_8hosts``: the 69-bus feeder, 700 EVs on eight hosts (the shipped 120-EV policy, shared
  over local observations); target median ≤ 50 ms.

The breakdown (median over ticks, ms) follows the critical path: ``clock_to_host`` (the last
host to hear /clock), ``host_policy`` (observation, policy and action mapping of the slowest
host), ``host_publish`` (building and publishing its EvDispatch), ``dispatch_to_dso`` (from the
last host's publish to the DSO's callback), ``solve`` (the OPF and its bookkeeping) and
``state_publish``; ``host_settle_previous`` is the slowest host's settling of tick t−1
(rewards, ``ev.csv``, its state file), which a host does before it reads /clock of t and so
sits inside ``clock_to_host``. DDS and serialisation together are ``clock_to_host +
dispatch_to_dso``;
serialisation alone is timed apart (``rclpy.serialization`` of a message of the host's size).

Recording (issue 19): each case runs twice side by side, once as ``scripts/run`` does by
default (the recorder writing every topic into ``graph.mcap``) and once with ``--no-record``;
``median_ms`` and the breakdown are the recorded run's, ``median_no_record_ms`` the other's, and
``record_over_no_record_ratio`` = median with / median without (target ≤ 1.10).

Signatures (issue 22): ``run.security: signed`` is the default, so every case above runs signed.
``security_critical_path_ms`` is the signing work on one tick's critical path, timed in-process
on messages of the case's size with the real keys and checks: a host's digest and Ed25519
signature of its dispatch, the DSO's check of the last host's dispatch (plausibility, digest,
signature: the DSO checks each dispatch as it arrives, so the earlier hosts' checks overlap its
wait for the last one), the DSO's seal of the GridState and a host's check of it (target ≤ 1 ms
at 700 EVs). ``dso_check_all_hosts_ms`` is the DSO's whole checking work per tick. Each case
also runs a third time with ``run.security=off`` (recording on), side by side:
``median_security_off_ms`` and ``signed_minus_off_ms`` (whole-day medians move by more than
1 ms from run to run, so the in-process figure is the one that resolves the cost).

Rerun (an idle machine; nothing else on the cores): ``.venv/bin/python benchmarks/graph_tick.py
[--cases 120ev_2hosts,700ev_8hosts] [--day 2016-12-07]``. The TSO day-ahead of a new fleet size
is solved once and cached. The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "config" / "scenarios"
POLICY = "la-dppo-ieee33-120ev-seed0.pt"
RECORD_TARGET_RATIO = 1.10  # the recording may add at most 10 % to the median tick
SECURITY_TARGET_MS = 1.0  # signing may add at most 1 ms to the median tick at 700 EVs


@dataclass(frozen=True)
class Case:
    """One launched graph: scenario, overrides and the median target (ms)."""

    scenario: str
    sets: tuple[str, ...]
    target_median_ms: float


CASES = {
    "120ev_2hosts": Case("ieee33_test_day.yaml", (), 15.0),
    "700ev_8hosts": Case("ieee69_test_day.yaml", ("ev.n_ev=700", f"ev.policy={POLICY}"), 50.0),
}


def launch(
    case: Case, day: str, out: Path, domain: int, n_ticks: int, record: bool, signed: bool = True
) -> Path:
    """Run the case's graph for the day (``record``: with graph.mcap; ``signed``:
    run.security signed, the default); the run folder."""
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }
    base = (f"day={day}", f"n_ticks={n_ticks}", "run.pacing=fast")
    base += () if signed else ("run.security=off",)
    sets = [a for s in (*base, *case.sets) for a in ("--set", s)]
    cmd = [str(ROOT / "scripts" / "run"), str(SCENARIOS / case.scenario), *sets]
    if not record:
        cmd.append("--no-record")
    proc = subprocess.run(
        [*cmd, "--out-dir", str(out)], env=env, capture_output=True, text=True, timeout=1800
    )
    if proc.returncode != 0:
        sys.exit(
            f"graph_tick: {case.scenario} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        )
    [run_dir] = [p.parent for p in out.glob("*/timing.csv")]
    return run_dir


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def tick_breakdown(run_dir: Path) -> dict[int, dict[str, float]]:
    """Per tick (from 1): latency and its critical-path parts, in ms."""
    dso = {
        int(r["tick"]): {k: float(v) for k, v in r.items() if k != "tick"}
        for r in _rows(run_dir / "timing.csv")
    }
    received: dict[int, dict[str, float]] = defaultdict(dict)
    for r in _rows(run_dir / "dispatch_timing.csv"):
        received[int(r["tick"])][r["host"]] = float(r["received_s"])
    hosts: dict[int, dict[str, dict[str, float]]] = defaultdict(dict)
    for path in sorted((run_dir / "hosts").glob("*.timing.csv")):
        name = path.name.removesuffix(".timing.csv")
        for r in _rows(path):
            hosts[int(r["tick"])][name] = {k: float(v) for k, v in r.items() if k != "tick"}
    out = {}
    for tick, d in sorted(dso.items()):
        if tick == 0:
            continue
        if d["n_ev_missing"] or len(received[tick]) < len(hosts[tick]) or not hosts[tick]:
            out[tick] = {"latency": (d["published_s"] - d["clock_s"]) * 1000.0, "missing": True}
            continue
        last = max(hosts[tick], key=lambda h: received[tick].get(h, np.inf))  # critical host
        h = hosts[tick][last]
        ms = 1000.0
        out[tick] = {
            "latency": (d["published_s"] - d["clock_s"]) * ms,
            "gather": (d["gathered_s"] - d["clock_s"]) * ms,
            "clock_to_host": (
                max(x["clock_received_s"] for x in hosts[tick].values()) - d["clock_s"]
            )
            * ms,
            "host_policy": max(x["decided_s"] - x["clock_received_s"] for x in hosts[tick].values())
            * ms,
            "host_publish": max(x["published_s"] - x["decided_s"] for x in hosts[tick].values())
            * ms,
            "dispatch_to_dso": (received[tick][last] - h["published_s"]) * ms,
            "solve": (d["solved_s"] - d["gathered_s"]) * ms,
            "state_publish": (d["published_s"] - d["solved_s"]) * ms,
            # before /clock of t: the hosts settling t-1 (rewards, ev.csv, state file)
            "host_settle_previous": max(
                (x["settled_s"] - x["state_received_s"] for x in hosts.get(tick - 1, {}).values()),
                default=np.nan,
            )
            * ms,
        }
    return out


def serialise_ms(n_ev: int, repeats: int = 200) -> float:
    """Median ms to serialise and deserialise one EvDispatch of n_ev EVs (rclpy, as DDS does)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from tsodso_msgs.msg import EvDispatch

    msg = EvDispatch(tick=1, host="ev_host_cs1", policy_sha256="0" * 64)
    msg.ev_id = [f"ev{i:04d}" for i in range(n_ev)]
    msg.bus = [2] * n_ev
    msg.connected = [True] * n_ev
    for field in ("p_kw", "q_kvar", "fr_kw", "fr_scheduled_kw", "energy_kwh"):
        setattr(msg, field, np.linspace(0.0, 1.0, n_ev))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        deserialize_message(serialize_message(msg), EvDispatch)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1000.0)


def security_ms(n_ev: int, n_hosts: int, n_bus: int, repeats: int = 200) -> dict[str, float]:
    """Median ms of the signing work on one tick's critical path (see the module docstring)."""

    from dso_node.dispatch_gate import DispatchGate
    from tsodso_core.signed import DISPATCH, GRID_STATE, seal, verify
    from tsodso_core.signing import Signer, Verifier, init_keystore, new_run_id
    from tsodso_msgs.msg import EvDispatch, GridState

    per = -(-n_ev // n_hosts)
    hosts = [f"ev_host_cs{h}" for h in range(n_hosts)]
    with tempfile.TemporaryDirectory() as tmp:
        init_keystore(Path(tmp), [*hosts, "dso_node"])
        keys = {h: Signer.from_keystore(Path(tmp), h) for h in [*hosts, "dso_node"]}
        verifier = Verifier.from_keystore(Path(tmp))
    run = new_run_id()
    groups = {h: {f"{h}_ev{i}": 2 for i in range(per)} for h in hosts}
    limits = {e: (11.0, 12.0) for g in groups.values() for e in g}
    gate = DispatchGate(hosts, groups, range(1, n_bus + 1), limits, verifier=verifier)
    msgs = []
    for h in hosts:
        m = EvDispatch(tick=5, host=h, policy_sha256="0" * 64, ev_id=list(groups[h]))
        m.bus, m.connected = [2] * per, [True] * per
        for field in ("p_kw", "q_kvar", "fr_kw", "fr_scheduled_kw", "energy_kwh"):
            setattr(m, field, np.linspace(0.0, 1.0, per))
        msgs.append(m)
    state = GridState(tick=5, n_ticks=96, feeder="f", bus=list(range(1, n_bus + 1)))
    for field in ("p_lmp_gbp_per_kwh", "q_lmp_gbp_per_kvarh", "voltage_pu"):
        setattr(state, field, np.linspace(0.0, 1.0, n_bus))
    state.settled_hosts, state.settled_dispatch_sha256 = hosts, ["ab" * 32] * n_hosts

    def timed(fn) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return float(np.median(times) * 1000.0)

    sign = timed(lambda: seal(msgs[0], keys[hosts[0]], DISPATCH, run, 5))
    for h, m in zip(hosts, msgs, strict=True):
        seal(m, keys[h], DISPATCH, run, 5)
    causes: list[str] = []
    check_one = timed(lambda: causes.append(gate.check_message(msgs[-1], run, 5)))
    check_all = timed(lambda: causes.extend(gate.check_message(m, run, 5) for m in msgs))
    assert set(causes) == {""}, set(causes)
    seal_state = timed(lambda: seal(state, keys["dso_node"], GRID_STATE, run, 5))
    check_state = timed(lambda: verify(verifier, state, GRID_STATE, 5, "dso_node", run))
    parts = {
        "host_sign_ms": sign,
        "dso_check_last_host_ms": check_one,
        "dso_seal_state_ms": seal_state,
        "host_check_state_ms": check_state,
    }
    return {k: round(v, 4) for k, v in parts.items()} | {
        "security_critical_path_ms": round(sum(parts.values()), 4),
        "dso_check_all_hosts_ms": round(check_all, 4),
    }


def summarise(
    name: str,
    case: Case,
    ticks: dict[int, dict[str, float]],
    n_ev: int,
    n_hosts: int,
    ticks_no_record: dict[int, dict[str, float]],
    mcap_bytes: int,
    ticks_security_off: dict[int, dict[str, float]],
    n_bus: int,
) -> dict:
    lat = np.array([t["latency"] for t in ticks.values()])
    plain = float(np.median([t["latency"] for t in ticks_no_record.values()]))
    ratio = float(np.median(lat)) / plain
    off = float(np.median([t["latency"] for t in ticks_security_off.values()]))
    whole = [t for t in ticks.values() if "missing" not in t]
    parts = {k: round(float(np.median([t[k] for t in whole])), 3) for k in whole[0] if whole}
    return {
        "case": name,
        "n_ev": n_ev,
        "n_hosts": n_hosts,
        "ticks_timed": len(lat),
        "ticks_with_a_host_missing": len(lat) - len(whole),
        "median_ms": round(float(np.median(lat)), 3),
        "p99_ms": round(float(np.percentile(lat, 99)), 3),
        "max_ms": round(float(lat.max()), 3),
        "target_median_ms": case.target_median_ms,
        "meets_target": bool(np.median(lat) <= case.target_median_ms),
        "median_parts_ms": parts,
        "serialise_one_host_dispatch_ms": round(serialise_ms(-(-n_ev // n_hosts)), 4),
        "median_no_record_ms": round(plain, 3),
        "record_over_no_record_ratio": round(ratio, 4),
        "record_target_ratio": RECORD_TARGET_RATIO,
        "record_meets_target": bool(ratio <= RECORD_TARGET_RATIO),
        "graph_mcap_bytes": mcap_bytes,
        "median_security_off_ms": round(off, 3),
        "signed_minus_off_ms": round(float(np.median(lat)) - off, 3),
        "security": security_ms(n_ev, n_hosts, n_bus),
        "security_target_ms": SECURITY_TARGET_MS,
    }


def _in_workspace() -> None:
    """Re-run this script under scripts/env.sh when the built messages are not importable."""
    try:
        import tsodso_msgs.msg  # noqa: F401
    except ImportError:
        if os.environ.get("TSODSO_GRAPH_TICK_REEXEC"):
            sys.exit("graph_tick: tsodso_msgs not importable: run ./scripts/bootstrap first")
        os.environ["TSODSO_GRAPH_TICK_REEXEC"] = "1"
        script = f'source "{ROOT}/scripts/env.sh" && exec python "{__file__}" "$@"'
        os.execvp("bash", ["bash", "-c", script, "graph_tick", *sys.argv[1:]])


def main() -> int:
    _in_workspace()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated: " + ", ".join(CASES))
    ap.add_argument("--day", default="2016-12-07", help="a December test day")
    ap.add_argument(
        "--ticks", type=int, default=96, help="ticks of the day (96: all; fewer to smoke-test)"
    )
    args = ap.parse_args()
    results = []
    for i, name in enumerate(c.strip() for c in args.cases.split(",")):
        if name not in CASES:
            sys.exit(f"graph_tick: unknown case {name!r}; choose from {', '.join(CASES)}")
        with tempfile.TemporaryDirectory() as tmp:
            # side by side: without the recorder, then as scripts/run runs by default
            plain_dir = launch(
                CASES[name], args.day, Path(tmp) / "off", 93 + 2 * i, args.ticks, False
            )
            ticks_plain = tick_breakdown(plain_dir)
            run_dir = launch(CASES[name], args.day, Path(tmp) / "on", 94 + 2 * i, args.ticks, True)
            ticks = tick_breakdown(run_dir)
            off_dir = launch(
                CASES[name], args.day, Path(tmp) / "unsigned", 97 + i, args.ticks, True, False
            )
            ticks_off = tick_breakdown(off_dir)
            n_bus = len({r["bus"] for r in _rows(run_dir / "ticks.csv")})
            n_hosts = len(list((run_dir / "hosts").glob("*.timing.csv")))
            n_ev = len({r["ev_id"] for r in _rows(run_dir / "ev.csv")})
            mcap_bytes = (run_dir / "graph.mcap").stat().st_size
        res = summarise(
            name, CASES[name], ticks, n_ev, n_hosts, ticks_plain, mcap_bytes, ticks_off, n_bus
        )
        results.append(res)
        print(
            f"{name}: median {res['median_ms']:.2f} ms, p99 {res['p99_ms']:.2f} ms "
            f"(target median <= {res['target_median_ms']:.0f} ms: "
            f"{'met' if res['meets_target'] else 'MISSED'}); parts {res['median_parts_ms']}"
        )
        print(
            f"{name}: recording graph.mcap ({res['graph_mcap_bytes'] / 1e6:.2f} MB): median "
            f"{res['median_ms']:.2f} ms with, {res['median_no_record_ms']:.2f} ms without, "
            f"ratio {res['record_over_no_record_ratio']:.3f} (target <= "
            f"{RECORD_TARGET_RATIO:.2f}: "
            f"{'met' if res['record_meets_target'] else 'MISSED'})"
        )
        sec = res["security"]
        print(
            f"{name}: signing on the critical path {sec['security_critical_path_ms']:.3f} ms "
            f"(target <= {SECURITY_TARGET_MS:.0f} ms at 700 EVs) {sec}; whole-day median "
            f"{res['median_ms']:.2f} ms signed, {res['median_security_off_ms']:.2f} ms off"
        )
    print(
        json.dumps(
            {"benchmark": "graph_tick", "day": args.day, "n_ticks": args.ticks, "cases": results}
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
