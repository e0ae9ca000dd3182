"""Benchmark: the lockstep with EV hosts on other "machines" (network namespaces) vs localhost.

Runs of the 33-bus day with 8 EVs on two hosts, no TSO (constant substation price), real
DDS (rmw_fastrtps_cpp), ``--ticks`` fast-paced ticks each:

1. localhost: every node in this machine's namespace (the launcher starts the hosts);
2. namespaces: the DSO side in a core namespace, each host alone (``scripts/launch.py --host``)
   in a namespace of its own, joined by veth pairs to a bridge (multicast discovery);
3. link faults: as 2, with ``run.dispatch_deadline_s`` = ``--deadline-s``; ``--cuts`` times the
   home host's link is taken down until the DSO has missed it for 3 ticks, then brought up;
4. one long cut (``--long-cut-s``, default 26 s: beyond Fast DDS's 20 s participant lease) in a
   paced day (1 s per tick); it fails unless the host rejoins with every missed tick marked.

Tick latency is the wall time from one tick's solve to the next's (the DSO's log stamps): the
lockstep's period (``/clock`` → every host's ``/ev/dispatch`` → solve → ``/dso/grid_state``).
Rejoin time is from ``ip link set … up`` to the DSO's solve of the first tick settled with the
host's dispatch again. A 10 ms netem delay is measured only if the kernel offers ``netem``; the
output says why not otherwise. Namespaces are deleted at the end, also on failure.

Rerun (as root): ``source scripts/env.sh && python benchmarks/graph_edge.py [--ticks 96]
[--cuts 3]``. It prints a table and, last, one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import _paths

_paths.add_tests("graph")

import netns  # noqa: E402
from edge_runs import (  # noqa: E402
    HOSTS,
    SHORT_DAY,
    EdgeRun,
    Proc,
    env_for,
    launch_argv,
    missing_ticks,
    percentile,
    read_ev,
    tick_latencies_s,
    tick_walls,
)

LAN = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}


def _latency(dso_log: str) -> dict[str, float]:
    lat = tick_latencies_s(dso_log)
    return {
        "median_ms": round(1e3 * percentile(lat, 50), 2),
        "p99_ms": round(1e3 * percentile(lat, 99), 2),
        "n": len(lat),
    }


def localhost(args: argparse.Namespace, folder: Path, domain: int) -> dict[str, float]:
    env = env_for({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)})
    argv = launch_argv("--ticks", str(args.ticks), *SHORT_DAY, "--verbose", out_dir=folder)
    p = Proc(argv, env, folder.with_suffix(".log"))
    try:
        if p.wait(600) != 0:
            sys.exit(f"graph_edge: the localhost run failed:\n{p.output[-3000:]}")
    finally:
        p.stop()
    return _latency(p.output)


def edge(
    args: argparse.Namespace, folder: Path, domain: int, delay_ms: float = 0.0
) -> dict[str, float]:
    with netns.topology(len(HOSTS)) as topo:
        for i in range(len(HOSTS)) if delay_ms else ():
            topo.add_delay(i, delay_ms)
        run = EdgeRun(
            topo,
            ("--ticks", str(args.ticks), *SHORT_DAY),
            folder,
            {**LAN, "ROS_DOMAIN_ID": str(domain)},
            core_args=("--verbose",),
        )
        try:
            if not run.wait(600) or run.core.proc.returncode != 0:
                sys.exit(f"graph_edge: the namespace run failed:\n{run.report()}")
        finally:
            run.stop()
    return _latency(run.core.output)


def link_faults(args: argparse.Namespace, folder: Path, domain: int) -> dict[str, float]:
    cut, host = 1, HOSTS[1]
    rejoin_s: list[float] = []
    with netns.topology(len(HOSTS)) as topo:
        run = EdgeRun(
            topo,
            (
                "--ticks",
                str(args.ticks),
                *SHORT_DAY,
                "--set",
                f"run.dispatch_deadline_s={args.deadline_s}",
            ),
            folder,
            {**LAN, "ROS_DOMAIN_ID": str(domain)},
            core_args=("--verbose",),
        )
        try:
            for _ in range(args.cuts):
                while len(tick_walls(run.core.output)) < 2 and run.core.proc.poll() is None:
                    time.sleep(0.02)
                before = len(missing_ticks(run.core.output, host))
                topo.set_link(cut, up=False)
                while (
                    len(missing_ticks(run.core.output, host)) < before + 3
                    and run.core.proc.poll() is None
                ):
                    time.sleep(0.02)
                up_at = time.time()
                topo.set_link(cut, up=True)
                last_missed = max(missing_ticks(run.core.output, host))
                while run.core.proc.poll() is None:
                    out = run.core.output
                    walls = tick_walls(out)
                    back = [
                        t for t in walls if t > last_missed and t not in missing_ticks(out, host)
                    ]
                    if back:
                        rejoin_s.append(walls[min(back)] - up_at)
                        break
                    time.sleep(0.02)
            if not run.wait(600) or run.core.proc.returncode != 0:
                sys.exit(f"graph_edge: the link-fault run failed:\n{run.report()}")
        finally:
            topo.set_link(cut, up=True)
            run.stop()
    if len(rejoin_s) < args.cuts:
        sys.exit(
            f"graph_edge: only {len(rejoin_s)} of {args.cuts} cuts ended in a rejoin "
            f"(the day ran out: raise --ticks)\n{run.report()}"
        )
    return {
        "rejoin_s": [round(x, 3) for x in rejoin_s],
        "rejoin_median_s": round(percentile(rejoin_s, 50), 3),
        "rejoin_max_s": round(max(rejoin_s), 3),
        "n_cuts": len(rejoin_s),
    }


def long_cut(args: argparse.Namespace, folder: Path, domain: int) -> dict[str, float]:
    """One cut longer than Fast DDS's participant lease (20 s): the DSO forgets the host's
    participant and rediscovers it; paced at 1 s per tick (``--rtf 900``)."""
    cut, host = 1, HOSTS[1]
    n_ticks = int(args.long_cut_s) + 20
    with netns.topology(len(HOSTS)) as topo:
        run = EdgeRun(
            topo,
            (
                *("--ticks", str(n_ticks), *SHORT_DAY, "--pacing", "realtime", "--rtf", "900"),
                *("--set", "run.dispatch_deadline_s=0.4"),
            ),
            folder,
            {**LAN, "ROS_DOMAIN_ID": str(domain)},
            core_args=("--verbose",),
        )
        try:
            while len(tick_walls(run.core.output)) < 5 and run.core.proc.poll() is None:
                time.sleep(0.05)
            topo.set_link(cut, up=False)
            time.sleep(args.long_cut_s)
            up_at = time.time()
            topo.set_link(cut, up=True)
            if not run.wait(600) or run.core.proc.returncode != 0:
                sys.exit(f"graph_edge: the long-cut run failed:\n{run.report()}")
        finally:
            topo.set_link(cut, up=True)
            run.stop()
    out = run.core.output
    missed = missing_ticks(out, host)
    walls = tick_walls(out)
    back = [t for t in walls if missed and t > missed[-1]]
    ev = read_ev([run.host_dirs()[cut]])
    marked = sorted(ev.loc[ev["dispatch_settled"] == 0, "tick"].unique().tolist())
    if not back or marked != missed or ev.groupby("tick")["ev_id"].count().nunique() != 1:
        sys.exit(
            f"graph_edge: after the long cut the host did not rejoin consistently:\n"
            f"missed {missed}, marked {marked}\n{run.report()}"
        )
    return {"rejoin_s": round(walls[min(back)] - up_at, 3), "ticks_missed": len(missed)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=96, help="ticks per run (default 96)")
    ap.add_argument("--cuts", type=int, default=3, help="link cuts in the fault run")
    ap.add_argument("--deadline-s", type=float, default=1.0, help="DSO dispatch deadline, s")
    ap.add_argument("--domain", type=int, default=93, help="ROS_DOMAIN_ID of the runs")
    ap.add_argument(
        "--long-cut-s",
        type=float,
        default=26.0,
        help="one cut this long (beyond the 20 s DDS lease); 0 = skip",
    )
    args = ap.parse_args()
    why = netns.available()
    if why is not None:
        sys.exit(f"graph_edge: needs network namespaces: {why}")
    try:
        import tsodso_msgs.msg  # noqa: F401
    except ImportError:
        sys.exit("graph_edge: the nodes need the built workspace: source scripts/env.sh first")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        local = localhost(args, root / "local", args.domain)
        spaced = edge(args, root / "netns", args.domain)
        no_netem = netns.netem_unavailable()
        delayed = None if no_netem else edge(args, root / "netem", args.domain, delay_ms=10.0)
        faults = link_faults(args, root / "faults", args.domain)
        long = long_cut(args, root / "long", args.domain) if args.long_cut_s > 0 else None
    print(f"{'run':28} {'median ms':>10} {'p99 ms':>8} {'ticks':>6}")
    rows = [("localhost", local), ("namespaces (veth, bridge)", spaced)]
    rows += [("namespaces + 10 ms netem", delayed)] if delayed else []
    for name, r in rows:
        print(f"{name:28} {r['median_ms']:10.2f} {r['p99_ms']:8.2f} {r['n']:6d}")
    if no_netem:
        print(f"namespaces + 10 ms netem: not measured ({no_netem})")
    print(
        f"rejoin after the link is back: median {faults['rejoin_median_s']:.3f} s, max "
        f"{faults['rejoin_max_s']:.3f} s over {faults['n_cuts']} cuts {faults['rejoin_s']} "
        f"(dispatch deadline {args.deadline_s} s)"
    )
    if long is not None:
        print(
            f"rejoin after a {args.long_cut_s:.0f} s cut (beyond the lease): "
            f"{long['rejoin_s']:.3f} s, {long['ticks_missed']} ticks missed, each marked idle "
            "in ev.csv"
        )
    out = {
        "tick_latency_localhost_median_ms": local["median_ms"],
        "tick_latency_localhost_p99_ms": local["p99_ms"],
        "tick_latency_netns_median_ms": spaced["median_ms"],
        "tick_latency_netns_p99_ms": spaced["p99_ms"],
        "tick_latency_ratio_netns_to_localhost_median": round(
            spaced["median_ms"] / local["median_ms"], 3
        ),
        "tick_latency_netem_10ms_median_ms": delayed["median_ms"] if delayed else None,
        "tick_latency_netem_10ms_p99_ms": delayed["p99_ms"] if delayed else None,
        "netem_not_measured_because": no_netem,
        "rejoin_after_link_up_median_s": faults["rejoin_median_s"],
        "rejoin_after_link_up_max_s": faults["rejoin_max_s"],
        "n_link_cuts": faults["n_cuts"],
        "long_cut_s": args.long_cut_s if long else None,
        "rejoin_after_long_cut_s": long["rejoin_s"] if long else None,
        "dispatch_deadline_s": args.deadline_s,
        "n_ticks": args.ticks,
        "n_ev": 8,
        "n_hosts": len(HOSTS),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
