"""What a trained policy does, in one figure: where its gap to the oracle lies (issue 21, §6).

    python -m tsodso_experiments.diagnostics \
        --policy policies/la-dppo-ieee33-120ev-presence-seed1.pt --days december \
        --day 2016-12-07 --out reports/learning-presence/diagnostics/la-dppo-seed1

Runs the policy deterministically through the evaluation environment (``evaluate``'s method
loading, observation layout and settlement) on ``--days`` and, on ``--day``, the oracle beside
it. Writes:

* ``actions.csv``: per station type (home, office) and hour of the day, the 10th, 50th and
  90th percentiles of the actions a_fr, a_p, a_q of the EVs plugged in (eq. action, clipped into
  its box as the mapping does), and the FR the EVs held over the R̃ scheduled to them
  (plugged in only: an EV away holds nothing);
* ``day.csv``: per tick of ``--day``, the fleet's R̃ (all, and of the EVs plugged in), the FR
  held by the policy and by the oracle, and the mean energy per station type under both;
* ``diagnostics.json``: the same in sums (held / scheduled, saturated actions, energy at the
  declared departures against the target) and the command;
* ``diagnostics.png``: the action distributions per type and hour (row 1); FR held against R̃
  and energy at departures (row 2); the energy trajectories against the oracle's (row 3).

Units: kW per vehicle summed over the EVs (the fleet's agents), kWh per vehicle, hours.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ev_agents.dispatch import clip_actions
from tso_node.schedules import DayAheadProvider
from tsodso_core.clock import TICK_H, TICKS_PER_DAY
from tsodso_core.fleet import STATION_TYPES
from tsodso_core.runfolder import write_json
from tsodso_core.scenario import ScenarioError, load_scenario, parse_override
from tsodso_env.env import TsoDsoEvEnv, VectorEnvCore

from .day_figures import write_csv
from .evaluate import EvaluationError, Method, begin_method_day, load_method, parse_eval_days

ACTIONS = ("a_fr", "a_p", "a_q")
QUANTILES = (10, 50, 90)
SATURATED = 0.99  # |a| at or beyond this counts as at its bound


def run_day(core: VectorEnvCore, method: Method, day: Any) -> dict[str, np.ndarray]:
    """One day of ``method``: per tick (T, n) the clipped actions (T, n, 3), plugged in, R held,
    R̃ scheduled, and the energy at the start of each tick and after the last (T + 1, n)."""
    obs = begin_method_day(core, method, day)
    n = core.n
    rec: dict[str, list[np.ndarray]] = {k: [] for k in ("actions", "connected", "fr", "sched")}
    energy = [core.fleet_day.energy_kwh.copy()]
    done = False
    while not done:
        a = clip_actions(np.asarray(method.act(obs), dtype=float), n)
        obs, _, done, info = core.step_arrays(a)
        d = info["dispatch"]
        rec["actions"].append(a)
        rec["connected"].append(np.asarray(d["connected"], dtype=bool))
        rec["fr"].append(np.asarray(d["fr_kw"], dtype=float))
        rec["sched"].append(np.asarray(d["fr_scheduled_kw"], dtype=float))
        energy.append(core.fleet_day.energy_kwh.copy())
    out = {k: np.stack(v) for k, v in rec.items()}
    out["energy"] = np.stack(energy)
    return out


def departures(core: VectorEnvCore, energy: np.ndarray) -> np.ndarray:
    """Energy at each real departure of the day less its declared target, kWh (one per trip)."""
    plan = core.fleet_day.plan
    gaps = []
    horizon = min(energy.shape[0] - 1, plan.n_ticks - 1)  # the ticks run (n_ticks), less one
    for t in range(horizon):  # a home EV still plugged in at midnight is not leaving
        leaving = plan.connected[t] & ~plan.connected[t + 1]
        for i in np.flatnonzero(leaving):
            gaps.append(energy[t + 1, i] - plan.pending_target_kwh[t, i])
    return np.asarray(gaps, dtype=float)


def action_table(runs: Sequence[dict[str, np.ndarray]], types: np.ndarray) -> list[dict]:
    """Per station type and hour: action percentiles of the EVs plugged in; FR held / R̃."""
    rows = []
    hour = (np.arange(TICKS_PER_DAY) * TICK_H).astype(int)
    for code, name in enumerate(STATION_TYPES):
        cols = types == code
        if not cols.any():
            continue
        for h in range(24):
            ticks = np.flatnonzero(hour[: runs[0]["actions"].shape[0]] == h)
            a = np.concatenate([r["actions"][ticks][:, cols] for r in runs])  # (k, m, 3)
            on = np.concatenate([r["connected"][ticks][:, cols] for r in runs])
            fr = np.concatenate([r["fr"][ticks][:, cols] for r in runs])
            sched = np.concatenate([r["sched"][ticks][:, cols] for r in runs])
            row: dict[str, Any] = {"station_type": name, "hour": h, "ev_ticks": int(on.sum())}
            for j, key in enumerate(ACTIONS):
                vals = a[..., j][on]
                for q in QUANTILES:
                    row[f"{key}_p{q}"] = float(np.percentile(vals, q)) if vals.size else np.nan
            held, due = float(fr[on].sum()), float(sched[on].sum())
            row["fr_held_over_scheduled"] = held / due if due > 0 else np.nan
            rows.append(row)
    return rows


def summary(
    runs: Sequence[dict[str, np.ndarray]], types: np.ndarray, gaps: dict[str, np.ndarray]
) -> dict[str, Any]:
    """Sums over the days: FR held over scheduled, saturated actions, departures."""
    out: dict[str, Any] = {}
    for code, name in enumerate(STATION_TYPES):
        cols = types == code
        if not cols.any():
            continue
        on = np.concatenate([r["connected"][:, cols] for r in runs])
        a = np.concatenate([r["actions"][:, cols] for r in runs])[on]
        fr = np.concatenate([r["fr"][:, cols] for r in runs])
        sched = np.concatenate([r["sched"][:, cols] for r in runs])
        out[name] = {
            "ev_ticks_plugged_in": int(on.sum()),
            "fr_held_over_scheduled_plugged_in": float(fr[on].sum() / max(sched[on].sum(), 1e-12)),
            "fr_scheduled_while_away_share": float(sched[~on].sum() / max(sched.sum(), 1e-12)),
            "a_fr_at_1_share": float(np.mean(a[:, 0] >= SATURATED)),
            "a_p_at_bound_share": float(np.mean(np.abs(a[:, 1]) >= SATURATED)),
            "a_q_at_bound_share": float(np.mean(np.abs(a[:, 2]) >= SATURATED)),
            "a_q_mean": float(np.mean(a[:, 2])),
        }
    for who, g in gaps.items():
        out[f"departures_{who}"] = {
            "n": int(g.size),
            "short_of_declared_target": int(np.sum(g < -1e-6)),
            "mean_kwh_above_target": float(np.mean(g)) if g.size else 0.0,
        }
    return out


def day_rows(
    policy: dict[str, np.ndarray], oracle: dict[str, np.ndarray], types: np.ndarray
) -> list[dict]:
    """Per tick of the day: fleet R̃ and R (policy, oracle); mean energy per type."""
    rows = []
    for t in range(policy["fr"].shape[0]):
        row = {
            "tick": t,
            "fr_scheduled_kw": float(policy["sched"][t].sum()),
            "fr_scheduled_plugged_in_kw": float(policy["sched"][t][policy["connected"][t]].sum()),
            "fr_held_policy_kw": float(policy["fr"][t].sum()),
            "fr_held_oracle_kw": float(oracle["fr"][t].sum()),
        }
        for code, name in enumerate(STATION_TYPES):
            cols = types == code
            if cols.any():
                row[f"energy_{name}_policy_kwh"] = float(policy["energy"][t, cols].mean())
                row[f"energy_{name}_oracle_kwh"] = float(oracle["energy"][t, cols].mean())
        rows.append(row)
    return rows


def plot(
    table: list[dict],
    policy: dict[str, np.ndarray],
    oracle: dict[str, np.ndarray],
    gaps: dict[str, np.ndarray],
    types: np.ndarray,
    path: Path,
    title: str,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 3, figsize=(13, 10))
    for j, key in enumerate(ACTIONS):
        for k, name in enumerate(STATION_TYPES):
            rows = [r for r in table if r["station_type"] == name]
            if not rows:
                continue
            h = np.array([r["hour"] for r in rows]) + 0.5
            lo, mid, hi = (np.array([r[f"{key}_p{q}"] for r in rows]) for q in QUANTILES)
            ax[0, j].plot(h, mid, color=f"C{k}", label=f"{name} (median)")
            ax[0, j].fill_between(h, lo, hi, color=f"C{k}", alpha=0.2, label=f"{name} 10–90 %")
        ax[0, j].set_title(f"{key} of the EVs plugged in, per hour", fontsize=9)
        ax[0, j].set_xlim(0, 24)
        ax[0, j].set_ylim(-1.05 if key != "a_fr" else -0.05, 1.05)
    ax[0, 0].legend(fontsize=7)
    x = np.arange(policy["fr"].shape[0]) * TICK_H
    ax[1, 0].step(x, policy["sched"].sum(1), where="post", color="grey", label="R̃ scheduled")
    sched_on = np.where(policy["connected"], policy["sched"], 0.0).sum(1)
    ax[1, 0].step(x, sched_on, where="post", color="grey", ls=":", label="R̃ of EVs plugged in")
    ax[1, 0].step(x, policy["fr"].sum(1), where="post", label="R held, policy")
    ax[1, 0].step(x, oracle["fr"].sum(1), where="post", ls="--", color="k", label="R held, oracle")
    ax[1, 0].set_title("FR on the day (kW, all EVs)", fontsize=9)
    ax[1, 0].legend(fontsize=7)
    for k, name in enumerate(STATION_TYPES):
        rows = [r for r in table if r["station_type"] == name]
        if rows:
            h = np.array([r["hour"] for r in rows]) + 0.5
            share = [r["fr_held_over_scheduled"] for r in rows]
            ax[1, 1].plot(h, share, color=f"C{k}", marker=".", label=name)
    ax[1, 1].set_title("FR held / R̃ of the EVs plugged in, per hour (all days)", fontsize=9)
    ax[1, 1].set_ylim(0, 1.05)
    ax[1, 1].legend(fontsize=7)
    bins = np.linspace(
        min(min((g.min() for g in gaps.values() if g.size), default=0.0), 0.0),
        max(max((g.max() for g in gaps.values() if g.size), default=1.0), 1.0),
        25,
    )
    for who, g in gaps.items():
        ax[1, 2].hist(g, bins=bins, alpha=0.5, label=who)
    ax[1, 2].axvline(0, color="red", lw=1)
    ax[1, 2].set_title("energy at departure − declared target (kWh), the day", fontsize=9)
    ax[1, 2].legend(fontsize=7)
    xe = np.arange(policy["energy"].shape[0]) * TICK_H
    for k, name in enumerate(STATION_TYPES[:2]):
        cols = types == k
        if cols.any():
            ax[2, k].plot(xe, policy["energy"][:, cols].mean(1), label="policy")
            ax[2, k].plot(xe, oracle["energy"][:, cols].mean(1), "k--", label="oracle")
            ax[2, k].set_title(f"mean energy, {name} EVs (kWh)", fontsize=9)
            ax[2, k].legend(fontsize=7)
    gap = np.abs(policy["energy"] - oracle["energy"]).max(0)
    for c, i in enumerate(np.argsort(gap)[::-1][:3]):
        ax[2, 2].plot(xe, policy["energy"][:, i], color=f"C{c}", label=f"EV {i}, policy")
        ax[2, 2].plot(xe, oracle["energy"][:, i], color=f"C{c}", ls="--")
    ax[2, 2].set_title("the 3 EVs furthest from the oracle (dashed), kWh", fontsize=9)
    ax[2, 2].legend(fontsize=7)
    for a in ax[1:, :].flat:
        a.set_xlabel("hour of the day")
    for a in ax.flat:
        a.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None, provider: DayAheadProvider | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tsodso_experiments.diagnostics", description=__doc__
    )
    p.add_argument("--scenario", default="config/scenarios/ieee33_train.yaml")
    p.add_argument("--policy", required=True, help="a trained policy file (or any method)")
    p.add_argument("--days", default="december", help="days of the action statistics")
    p.add_argument("--day", required=True, help="the day drawn beside the oracle (YYYY-MM-DD)")
    p.add_argument("--split", choices=("test", "train"), default="test")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    try:
        days = parse_eval_days(args.days, args.split)
        (day,) = parse_eval_days(args.day, args.split)
        scenario = load_scenario(args.scenario, dict(parse_override(s) for s in args.set))
        env = TsoDsoEvEnv(scenario, provider=provider, split=args.split, days=sorted({*days, day}))
        method = load_method(args.policy, env.core)
        oracle = load_method("oracle", env.core)
    except (EvaluationError, ScenarioError, ValueError) as exc:
        print(f"diagnostics: {exc}", file=sys.stderr)
        return 2
    core = env.core
    types = np.asarray(core.fleet.station_type)
    runs = [run_day(core, method, d) for d in days]
    mine = run_day(core, method, day)
    gaps = {"policy": departures(core, mine["energy"])}
    theirs = run_day(core, oracle, day)
    gaps["oracle"] = departures(core, theirs["energy"])
    table = action_table(runs, types)
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "actions.csv", list(table[0]), table)
    per_tick = day_rows(mine, theirs, types)
    write_csv(args.out / "day.csv", list(per_tick[0]), per_tick)
    doc = {
        "command": "python -m tsodso_experiments.diagnostics "
        + shlex.join(sys.argv[1:] if argv is None else argv),
        "policy": str(args.policy),
        "observation": list(core.obs_layout),
        "days": [d.isoformat() for d in days],
        "day": day.isoformat(),
        "by_station_type": summary(runs, types, gaps),
    }
    write_json(args.out / "diagnostics.json", doc)
    plot(table, mine, theirs, gaps, types, args.out / "diagnostics.png", f"{args.policy}, {day}")
    print(json.dumps(doc["by_station_type"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
