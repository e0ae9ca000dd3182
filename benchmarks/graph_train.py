"""Benchmark: training through the live ROS graph at 120 EVs, LA-DPPO against DPPO.

For each algorithm it launches ``scripts/launch.py --mode train`` (TSO, DSO, the two learning EV
hosts of the 33-bus scenario and the ``lapg_trainer`` node, real DDS on localhost, a ROS domain
of its own) for ``--iterations`` iterations of full 96-tick days, then reads the trainer's
``metrics.csv``: the bytes the trainer received per iteration (UploadInnovation requests and
LapgReport messages, as serialised) and the wall time per iteration. It prints a table and, as
its last line, one JSON object; the first iteration (start-up, first solves) is left out.

Rerun: ``.venv/bin/python benchmarks/graph_train.py [--iterations 6] [--days 2016-03-02]``. It
needs the built workspace (``scripts/bootstrap``) and the day's schedule is solved once if not
cached.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "config" / "scenarios" / "ieee33_train.yaml"


def run(algo: str, iterations: int, days: str, out: Path) -> list[dict[str, str]]:
    env = {**os.environ, "ROS_DOMAIN_ID": "91", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cmd = [
        str(ROOT / "scripts" / "run"),
        str(SCENARIO),
        "--mode",
        "train",
        "--algo",
        algo,
        "--iterations",
        str(iterations),
        "--set",
        f"train.days=[{days}]",
        "--out-dir",
        str(out),
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0:
        sys.exit(f"graph_train: {algo} run failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    [metrics] = out.glob("*/metrics.csv")
    with metrics.open() as f:
        return list(csv.DictReader(f))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--days", default="2016-03-02", help="comma-separated training days")
    args = ap.parse_args()
    out: dict[str, float] = {}
    print(f"{'algo':8} {'bytes/it':>12} {'uploads/it':>10} {'reports B/it':>12} {'wall s/it':>9}")
    for algo in ("la-dppo", "dppo"):
        with tempfile.TemporaryDirectory() as tmp:
            rows = run(algo, args.iterations, args.days, Path(tmp))[1:]
        b = statistics.mean(int(r["upload_bytes"]) + int(r["report_bytes"]) for r in rows)
        up = statistics.mean(int(r["uploads"]) for r in rows)
        rep = statistics.mean(int(r["report_bytes"]) for r in rows)
        wall = statistics.median(float(r["wall_s"]) for r in rows)
        print(f"{algo:8} {b:12.0f} {up:10.1f} {rep:12.0f} {wall:9.2f}")
        key = algo.replace("-", "_")
        out |= {
            f"{key}_bytes_per_iteration": round(b),
            f"{key}_uploads_per_iteration": round(up, 1),
            f"{key}_report_bytes_per_iteration": round(rep),
            f"{key}_wall_s_per_iteration_median": round(wall, 3),
        }
    out["bytes_ratio_la_dppo_to_dppo"] = round(
        out["la_dppo_bytes_per_iteration"] / out["dppo_bytes_per_iteration"], 4
    )
    out["n_agents"], out["iterations_timed"] = 120, args.iterations - 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
