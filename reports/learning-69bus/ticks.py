"""One day tick by tick, a policy at its mean and sampled (issue 21 §4: why the mean fails).

    .venv/bin/python reports/learning-69bus/ticks.py POLICY --day 2016-12-11 [--n-ev 700] \
        [--scale 0.75 ...] --out reports/learning-69bus/sampled/ticks-2016-12-11.csv

For each way of acting (``POLICY`` and ``POLICY@sample``, or ``POLICY@sample:0:SCALE`` for each
``--scale``, as ``scripts/evaluate`` acts) and
tick: the mean a_p of the EVs plugged in, the EVs' P summed (kW per vehicle), the reward of the
tick summed over EVs (GBP) and the highest P-LMP the DSO settled at an EV's bus (GBP/kWh), on
the 69-bus test scenario. Prints each method's day total.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
from pathlib import Path

import numpy as np

from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv
from tsodso_experiments.evaluate import begin_method_day, load_method

SCENARIO = "config/scenarios/ieee69_test_day.yaml"


def day_ticks(core, method, day: dt.date) -> list[dict]:
    """The method's day on ``core``, one row per tick."""
    obs = begin_method_day(core, method, day)
    rows, done, t = [], False, 0
    while not done:
        actions = method.act(obs)
        obs, rewards, done, info = core.step_arrays(actions)
        plugged = np.asarray(info["dispatch"]["connected"], dtype=bool)
        rows.append(
            {
                "method": method.name,
                "tick": t,
                "a_p_mean_plugged_in": float(actions[plugged, 1].mean()) if plugged.any() else 0.0,
                "p_kw_sum": float(np.sum(info["dispatch"]["p_kw"])),
                "reward_gbp": float(np.sum(rewards)),
                "lmp_p_max_gbp_per_kwh": float(np.max(info["lmp_p_gbp_per_kwh"])),
            }
        )
        t += 1
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policy")
    p.add_argument("--day", required=True)
    p.add_argument("--n-ev", type=int, default=700)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--scale", type=float, action="append", help="noise scales (default: 1)")
    args = p.parse_args()
    day = dt.date.fromisoformat(args.day)
    scenario = load_scenario(SCENARIO, {"ev.n_ev": args.n_ev})
    core = TsoDsoEvEnv(scenario, split="test", days=[day]).core
    rows = []
    sampled = [f"{args.policy}@sample:0:{x:g}" for x in args.scale or []]
    for spec in (args.policy, *(sampled or [f"{args.policy}@sample"])):
        mine = day_ticks(core, load_method(spec, core), day)
        print(f"{spec}: {sum(r['reward_gbp'] for r in mine):,.1f} GBP on {day}")
        rows += mine
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
