"""Evaluation of policies on whole days: revenue by part, per day and cumulative.

``scripts/evaluate --policy A,B,… --days december`` runs every method through the same
environment the trainer uses (``tsodso_env.env.VectorEnvCore``), acting with the mean action of a
trained policy (no sampling; ``POLICY@sample`` samples it, below), and writes ``evaluation.csv``
(one row per method and day), ``frequency.csv`` (per method, day and period: nadir and RoCoF
after the largest infeed loss with the EVs' FR as scheduled and as delivered), ``summary.json``
(cumulative per method) and ``cumulative_revenue.png``.

Methods (``--policy``, comma-separated):

* a ``save_policy`` file (DPPO, LA-DPPO: one shared network);
* a ``ppo_policies.pt`` of independent PPO (``save_policy_set``: one network per EV, matched
  by EV id);
* either of those with ``@sample``, ``@sample:SEED`` (default seed 0) or ``@sample:SEED:SCALE``:
  the policy acting as it was trained, u = mean + std·ε drawn from its Gaussian, ε from EV k's
  own stream of the day (``ev_agents.network.action_noise``: the same on every rerun and for EV
  k in any fleet size); SCALE (default ``ev.action_noise_scale``, 1) multiplies the std.
  The mean action of a policy shared by hundreds of EVs can move them all at the same tick;
  sampling is the training's own way of acting. Live EV hosts act so with ``ev.action_seed``;
  with that key set, a policy file without the suffix is evaluated as ``@sample:<the seed>``,
  as those hosts act (and named so).
* ``rule:uncoordinated`` and ``rule:price_following`` (``ev_agents.rules``); the latter gets the
  day's substation prices as its reference, as in a live EV host;
* ``oracle``: the perfect-foresight optimum of the day, one convex program over all EVs and the
  feeder (``tsodso_baselines.oracle``), followed tick by tick;
* ``admm``: ADMM distributed control between the charging-station groups and the DSO, planned
  the day ahead against reduced demand/PV scenarios of training days and (ev.forecast:
  declared) scenarios of the EVs' sessions drawn from their declarations
  (``tsodso_baselines.admm``, ``tsodso_baselines.scenarios``), each group's planned totals
  split among its EVs plugged in at every tick; ``admm-mpc`` re-plans it hourly
  (``tsodso_baselines.mpc``); ``admm-perfect`` plans on the realised day (a reference).

The two model-based methods plan at the start of the day; ``plan_s`` is that planning's wall
time (ADMM: all its solves one after another, ``plan_parallel_s`` with the groups' solves in
parallel), and the ``plan_*`` columns its iterations, last residuals and messages.

Units: every revenue is GBP summed over the EVs and the day's ticks (Δt = 15 min: a tick's
energy is kW × 0.25 h), the sign of eq. reward dso: FR revenue, minus the energy cost, plus the
Q revenue, minus the FR penalty. ``per_ev_gbp`` is the total over the EVs divided by their
number.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import math
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from dso_node.profiles import ProfileError, parse_days
from ev_agents.checkpoint import PolicyFileError, load_any_policy
from ev_agents.network import DayNoise
from ev_agents.observation import unknown_features
from ev_agents.rules import RULE_POLICIES, make_rule_policy
from lapg_trainer.rollout import ActFn, rollout
from tso_node.frequency import simulate_schedule_period
from tso_node.result import DayAheadResult
from tso_node.schedules import DayAheadProvider
from tsodso_baselines.admm import NO_PLAN, AdmmConfig, solve_admm, station_groups
from tsodso_baselines.day_problem import Schedule
from tsodso_baselines.group_split import GroupSplit, split_groups
from tsodso_baselines.mpc import AdmmMpc
from tsodso_baselines.oracle import ev_day_of, follow_actions, grid_day_of, solve_centralised
from tsodso_baselines.scenarios import reduced_cases, reduced_day_scenarios
from tsodso_core.runfolder import CsvAppender, FolderBusyError, FolderLock, write_json
from tsodso_core.scenario import ScenarioError, load_scenario, parse_override
from tsodso_env.env import TsoDsoEvEnv, VectorEnvCore

from .compare import plot as plot_methods
from .compare import typed_row

# ADMM plans against this many reduced demand/PV scenarios (tsodso_baselines.scenarios)
ADMM_SCENARIOS = 5

RULE_PREFIX = "rule:"
SAMPLE_SUFFIX = "@sample"  # POLICY@sample[:SEED[:SCALE]]: the policy's sampled actions
#: a delivered nadir counts as below its limit only by more than this (1 mHz, the resolution
#: frequency is reported at), so solver rounding of a binding limit does not count
NADIR_TOL_HZ = 1e-3
PARTS = ("fr_revenue_gbp", "p_cost_gbp", "q_revenue_gbp", "penalty_gbp")
COLUMNS = (
    "method",
    "day",
    "total_gbp",
    "total_without_penalty_gbp",
    "fr_revenue_gbp",
    "p_revenue_gbp",
    "q_revenue_gbp",
    "penalty_gbp",
    "per_ev_gbp",
    "n_voltage_violations",
    "user_satisfaction",
    "nadir_scheduled_min_hz",
    "nadir_delivered_min_hz",
    "n_periods_nadir_below_limit_delivered",
    "rocof_max_hz_per_s",
    "decision_ms_p50",
    "decision_ms_p99",
    "plan_s",
    "plan_parallel_s",
    "plan_iterations",
    "plan_converged",
    "plan_primal_residual_kw",
    "plan_dual_residual_gbp_per_kw",
    "plan_messages",
    "n_departures_short",
    "energy_short_kwh",
    "travel_unserved_kwh",
    # the part of penalty_gbp owed by EVs not plugged in when their R̃ fell due (the TSO
    # scheduled it on their declared session): no real-time decision can avoid it
    "penalty_away_gbp",
)
FREQ_COLUMNS = (
    "method",
    "day",
    "period",
    "ev_reserve_scheduled_mw",
    "ev_reserve_delivered_mw",
    "nadir_scheduled_hz",
    "nadir_delivered_hz",
    "nadir_limit_hz",
    "rocof_hz_per_s",
    "rocof_limit_hz_per_s",
)


class EvaluationError(ValueError):
    """Bad evaluation input (a policy, a day); the message names the cause and the fix."""


def day_rewards_per_ev(core: VectorEnvCore, act: ActFn, days: Sequence[dt.date]) -> np.ndarray:
    """Each day's reward summed over ticks and averaged over EVs, GBP (len(days),)."""
    out = []
    for day in days:
        ep = rollout(core, act, day)
        out.append(float(ep.rewards_gbp.sum()) / ep.n_agents)
    return np.array(out)


# ------------------------------------------------------------------------------- methods
@dataclass
class Method:
    """A named way of acting: ``begin_day`` at each reset, then ``act`` per tick."""

    name: str
    act: Callable[[np.ndarray], np.ndarray]  # obs (n, d) -> env actions (n, 3)
    begin_day: Callable[[VectorEnvCore], None] = lambda core: None
    plan: dict[str, Any] = field(default_factory=lambda: dict(NO_PLAN))  # the day's planning
    #: what ``act`` observes (a policy's own layout); None: it reads no observation
    obs_layout: tuple[str, ...] | None = None


def _rule(name: str) -> Method:
    policy = make_rule_policy(name)

    def begin_day(core: VectorEnvCore) -> None:
        if hasattr(policy, "reset"):
            policy.reset()
        if hasattr(policy, "set_day_prices"):
            policy.set_day_prices(core.substation_price_gbp_per_kwh)

    return Method(
        f"{RULE_PREFIX}{name}", lambda obs: policy.act(obs), begin_day, obs_layout=policy.obs_layout
    )


def _following(
    name: str,
    plan_day: Callable[[VectorEnvCore], tuple[Schedule, dict]],
    split: bool = False,
) -> Method:
    """A model-based method: plan the day at reset, then act so the EVs follow the schedule:
    each EV its own set-points, or (``split``) each station group's planned totals split
    among its EVs plugged in now (``tsodso_baselines.group_split``)."""
    state: dict[str, Any] = {}

    def begin_day(core: VectorEnvCore) -> None:
        state["core"] = core
        state["schedule"], info = plan_day(core)
        if split:
            groups = station_groups(core.fleet.station_index)
            state["splits"] = [GroupSplit(core.fleet.limits, g) for g in groups]
        method.plan = {**NO_PLAN, **info}

    def act(obs: np.ndarray) -> np.ndarray:
        core, s = state["core"], state["schedule"]
        t = core.tick
        fr_sched = np.asarray(core.schedule.fr_scheduled_kw[t], dtype=float)
        p, q, r = s.p_kw[t], s.q_kvar[t], s.fr_kw[t]
        if split:
            p, q, r = split_groups(core.fleet_day, state["splits"], fr_sched, (p, q, r))
        return follow_actions(p, q, r, fr_sched, core.fleet.limits)

    method = Method(name, act, begin_day)
    return method


def _plan_oracle(core: VectorEnvCore) -> tuple[Schedule, dict]:
    res = solve_centralised(ev_day_of(core), grid_day_of(core))
    if core.fleet_day is not None and core.fleet_day.pooled_award() is not None:
        core.fleet_day.hold_planned(res.schedule.fr_kw)  # pooled firm FR: who holds it
    return res.schedule, {"plan_s": res.solve_s, "plan_parallel_s": res.solve_s}


def _plan_admm(
    core: VectorEnvCore, config: AdmmConfig, n_scenarios: int, declared: bool = True
) -> tuple[Schedule, dict]:
    """ADMM's day-ahead plan (``admm``): under ev.forecast: declared over ``n_scenarios``
    reduced joint scenarios of the EVs' sessions and the feeder's demand/PV
    (``reduced_day_scenarios``), under perfect over the known EV day and reduced demand/PV
    cases; or (``admm-perfect``, a reference) on the realised sessions."""
    assert core.dso is not None and core.day is not None
    ev = ev_day_of(core, declared=declared)
    groups = station_groups(core.fleet.station_index)
    if declared and core.fleet.uncertainty is not None:
        days = reduced_day_scenarios(core.dso, core.fleet, core.day, n_scenarios, core.n_ticks)
        grid = grid_day_of(core, tuple(d.case for d in days))
        res = solve_admm([replace(ev, plan=d.plan) for d in days], grid, groups, config)
    else:
        grid = grid_day_of(core, reduced_cases(core.dso, core.day, n_scenarios))
        res = solve_admm(ev, grid, groups, config)
    return res.schedule, {
        "plan_s": res.wall_s,
        "plan_parallel_s": res.parallel_wall_s,
        "plan_iterations": res.iterations,
        "plan_converged": res.converged,
        "plan_primal_residual_kw": res.primal_residual_kw[-1],
        "plan_dual_residual_gbp_per_kw": res.dual_residual_gbp_per_kw[-1],
        "plan_messages": res.messages,
    }


def sample_spec(spec: str) -> tuple[str, int | None, float | None]:
    """``'p.pt@sample[:SEED[:SCALE]]'`` → ``('p.pt', SEED, SCALE)`` (seed 0 if none, scale
    None if none: the scenario's ``ev.action_noise_scale``); others → (spec, None, None)."""
    head, sep, tail = spec.partition(SAMPLE_SUFFIX)
    if not sep:
        return spec, None, None
    if tail == "":
        return head, 0, None
    seed_text, colon, scale_text = tail[1:].partition(":")
    if tail.startswith(":") and seed_text.isdigit():
        if not colon:
            return head, int(seed_text), None
        scale = _finite_float(scale_text)
        if scale is not None and scale >= 0.0:
            return head, int(seed_text), scale
    raise EvaluationError(
        f"--policy {spec!r}: write {head}{SAMPLE_SUFFIX}, {head}{SAMPLE_SUFFIX}:SEED or "
        f"{head}{SAMPLE_SUFFIX}:SEED:SCALE (SEED a non-negative integer, SCALE a number ≥ 0: "
        "the std's multiple)"
    )


def _finite_float(text: str) -> float | None:
    """``float(text)`` if it is a finite number, else None."""
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _sampled(name: str, policy: Any, seed: int, scale: float) -> Method:
    """A policy file acting with sampled actions, ε of each EV and day from ``action_noise``,
    the std times ``scale``."""
    state: dict[str, Any] = {}

    def begin_day(core: VectorEnvCore) -> None:
        state["core"] = core
        agents = range(len(core.agent_ids))
        state["noise"] = DayNoise(seed, core.day.toordinal(), agents, core.n_ticks, scale)

    def act(obs: np.ndarray) -> np.ndarray:
        return state["noise"].actions(policy, obs, state["core"].tick)

    return Method(name, act, begin_day, obs_layout=tuple(policy.obs_layout))


def load_method(spec: str, core: VectorEnvCore) -> Method:
    """The method of one ``--policy`` entry; one clear error when it cannot be used."""
    spec = spec.strip()
    file_spec, seed, scale = sample_spec(spec)
    if seed is not None and not Path(file_spec).is_file():
        raise EvaluationError(
            f"--policy {spec!r}: {SAMPLE_SUFFIX} samples a policy file's Gaussian, and "
            f"{file_spec!r} is not a policy file (rules and baselines act as they are)"
        )
    if spec == "oracle":
        return _following("oracle", _plan_oracle)
    if spec == "admm-mpc":
        mpc = AdmmMpc(
            lambda core: grid_day_of(core, reduced_cases(core.dso, core.day, ADMM_SCENARIOS))
        )

        def begin_mpc(core: VectorEnvCore) -> None:
            mpc.begin_day(core)
            method.plan = mpc.report  # updated in place by every re-plan

        method = Method("admm-mpc", lambda obs: mpc.act(), begin_mpc)
        return method
    if spec in ("admm", "admm-perfect"):
        cfg, declared = AdmmConfig(), spec == "admm"
        return _following(
            spec, lambda core: _plan_admm(core, cfg, ADMM_SCENARIOS, declared), split=declared
        )
    if spec.startswith(RULE_PREFIX):
        name = spec[len(RULE_PREFIX) :]
        if name not in RULE_POLICIES:
            raise EvaluationError(
                f"unknown rule {spec!r}: use one of "
                f"{[RULE_PREFIX + n for n in sorted(RULE_POLICIES)]}"
            )
        return _rule(name)
    path = Path(file_spec)
    if not path.is_file():
        raise EvaluationError(
            f"--policy {spec!r} is neither a baseline (oracle, admm, admm-mpc, admm-perfect), a "
            "rule (rule:uncoordinated, rule:price_following) nor an existing policy file: give a "
            "policy.pt or ppo_policies.pt path"
        )
    try:
        policy = load_any_policy(path, agent_ids=core.agent_ids)
    except PolicyFileError as exc:
        raise EvaluationError(str(exc)) from None
    unknown = unknown_features(policy.obs_layout)
    if unknown:
        raise EvaluationError(
            f"{path} observes {unknown}, which the environment cannot build: use a policy of "
            "one of the layouts of ev_agents.observation.OBSERVATIONS"
        )
    ev = core.scenario.get("ev") or {}
    scenario_seed = ev.get("action_seed")
    if seed is None and scenario_seed is not None:  # as the live hosts of this scenario act
        seed, spec = int(scenario_seed), f"{file_spec}{SAMPLE_SUFFIX}:{int(scenario_seed)}"
    if seed is not None:
        if scale is None:  # the scenario's scale, named when it is not the trained Gaussian
            scale = float(ev.get("action_noise_scale", 1.0))
            if scale != 1.0:
                spec = f"{file_spec}{SAMPLE_SUFFIX}:{seed}:{scale:g}"
        return _sampled(spec, policy, seed, scale)
    return Method(
        str(path),
        lambda obs: policy.act(obs, deterministic=True),
        obs_layout=tuple(policy.obs_layout),
    )


# ------------------------------------------------------------------------------- days
def frequency_rows(
    result: DayAheadResult, fr_kw: np.ndarray, cohort_size: float
) -> list[dict[str, Any]]:
    """Per period: nadir and RoCoF after the largest infeed loss (P^L) with the EVs' FR as the
    TSO scheduled it (R̃) and as the EVs delivered it in real time (R, (T, n) kW per vehicle,
    times ``cohort_size`` vehicles per agent), ``tso_node.frequency``."""
    rows = []
    for t in range(fr_kw.shape[0]):
        sched = simulate_schedule_period(result, t)
        real = simulate_schedule_period(
            result, t, ev_delivered_kw=fr_kw[t], cohort_size=cohort_size
        )
        rows.append(
            {
                "period": t,
                "ev_reserve_scheduled_mw": float(result.ev_reserve_mw[t]),
                "ev_reserve_delivered_mw": float(np.clip(fr_kw[t], 0, None).sum())
                * cohort_size
                / 1e3,
                "nadir_scheduled_hz": float(sched.nadir_hz),
                "nadir_delivered_hz": float(real.nadir_hz),
                "nadir_limit_hz": float(sched.nadir_limit_hz),
                "rocof_hz_per_s": float(sched.rocof_hz_per_s),
                "rocof_limit_hz_per_s": float(sched.rocof_limit_hz_per_s),
            }
        )
    return rows


def day_ahead_result(core: VectorEnvCore, day: dt.date) -> DayAheadResult:
    """The TSO's day-ahead result in force on ``day`` for the environment's fleet (cached by
    it); with firm FR, the re-plan with the EVs' offer, so only for the day last reset."""
    forecast = core.fleet.day_ahead(day)
    if core.fr_delivery != "firm":
        return core.provider.result(forecast, day, core.n_ticks)
    if core.day != day or core.firm_offer_kw is None:
        raise ValueError(f"with firm FR the day-ahead of {day} is known after a reset to it")
    return core.provider.replanned_result(forecast, day, core.firm_offer_kw, core.n_ticks)[0]


def periods_below_nadir_limit(freq: Sequence[dict[str, Any]]) -> int:
    """Periods whose delivered nadir is more than NADIR_TOL_HZ below the limit."""
    return sum(r["nadir_delivered_hz"] < r["nadir_limit_hz"] - NADIR_TOL_HZ for r in freq)


def day_frequency(
    core: VectorEnvCore, day: dt.date, fr_kw: Sequence[np.ndarray]
) -> list[dict[str, Any]]:
    """:func:`frequency_rows` of a day just run, with the EVs' delivered FR of every tick."""
    result = day_ahead_result(core, day)
    return frequency_rows(result, np.stack(fr_kw), core.fleet.config.cohort_size)


def begin_method_day(core: VectorEnvCore, method: Method, day: dt.date) -> np.ndarray:
    """Reset ``core`` to ``day`` in the method's observation layout (a policy observes what it
    was trained on), start the method's day; the first observation."""
    if method.obs_layout is not None:
        core.obs_layout = method.obs_layout
    obs, _ = core.reset_arrays(day=day)
    method.begin_day(core)
    return obs


def evaluate_day(
    core: VectorEnvCore, method: Method, day: dt.date
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """One day with ``method``: the revenue parts over EVs and ticks, what it cost to act, and
    the frequency after the largest infeed loss in every period (the second value)."""
    obs = begin_method_day(core, method, day)
    sums = dict.fromkeys(PARTS, 0.0)
    total, n_viol, decide_ms, fr_kw, away_gbp = 0.0, 0, [], [], 0.0
    done, info = False, {}
    while not done:
        t0 = time.perf_counter()
        actions = method.act(obs)
        decide_ms.append((time.perf_counter() - t0) * 1e3)
        obs, rewards, done, info = core.step_arrays(actions)
        total += float(np.sum(rewards))
        for k in PARTS:
            sums[k] += float(np.sum(info["reward"][k]))
        n_viol += int(info["grid"]["n_voltage_violations"])
        fr_kw.append(np.asarray(info["dispatch"]["fr_kw"], dtype=float))
        away_gbp += float(np.sum(info["reward"]["penalty_gbp"][~info["dispatch"]["connected"]]))
    end = info["end_of_day"]
    freq = day_frequency(core, day, fr_kw)
    for r in freq:
        r.update(method=method.name, day=day.isoformat())
    row = {
        "method": method.name,
        "day": day.isoformat(),
        "total_gbp": total,
        "total_without_penalty_gbp": total + sums["penalty_gbp"],
        "fr_revenue_gbp": sums["fr_revenue_gbp"],
        "p_revenue_gbp": -sums["p_cost_gbp"],
        "q_revenue_gbp": sums["q_revenue_gbp"],
        "penalty_gbp": sums["penalty_gbp"],
        "per_ev_gbp": total / core.n,
        "n_voltage_violations": n_viol,
        "user_satisfaction": float(end["user_satisfaction"]),
        "nadir_scheduled_min_hz": min(r["nadir_scheduled_hz"] for r in freq),
        "nadir_delivered_min_hz": min(r["nadir_delivered_hz"] for r in freq),
        "n_periods_nadir_below_limit_delivered": periods_below_nadir_limit(freq),
        "rocof_max_hz_per_s": max(r["rocof_hz_per_s"] for r in freq),
        "decision_ms_p50": float(np.percentile(decide_ms, 50)),
        "decision_ms_p99": float(np.percentile(decide_ms, 99)),
        **method.plan,
        "n_departures_short": int(end["n_departures_short"]),
        "energy_short_kwh": float(end["energy_short_kwh"]),
        "travel_unserved_kwh": float(end["travel_unserved_kwh"]),
        "penalty_away_gbp": away_gbp,
    }
    return row, freq


def parse_eval_days(text: str, split: str = "test") -> list[dt.date]:
    """Days of ``split`` (``dso_node.profiles.parse_days``: a month's name or YYYY-MM-DD,...);
    EvaluationError naming the cause else."""
    try:
        return parse_days(text, split)
    except ProfileError as exc:
        raise EvaluationError(str(exc)) from None


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per method: the cumulative revenue parts, mean satisfaction, decision-time percentiles."""
    out: dict[str, Any] = {}
    for name in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == name]
        agg = {k: float(sum(r[k] for r in mine)) for k in (*COLUMNS[2:8], "n_voltage_violations")}
        out[name] = {
            "days": len(mine),
            **{f"cumulative_{k}" if k.endswith("_gbp") else k: v for k, v in agg.items()},
            "mean_user_satisfaction": float(np.mean([r["user_satisfaction"] for r in mine])),
            "nadir_scheduled_min_hz": min(r["nadir_scheduled_min_hz"] for r in mine),
            "nadir_delivered_min_hz": min(r["nadir_delivered_min_hz"] for r in mine),
            "rocof_max_hz_per_s": max(r["rocof_max_hz_per_s"] for r in mine),
            "decision_ms_p50": float(np.median([r["decision_ms_p50"] for r in mine])),
            "decision_ms_p99": float(np.max([r["decision_ms_p99"] for r in mine])),
            "plan_s_mean": float(np.mean([r["plan_s"] for r in mine])),
            "plan_parallel_s_mean": float(np.mean([r["plan_parallel_s"] for r in mine])),
            "plan_iterations_mean": float(np.mean([r["plan_iterations"] for r in mine])),
            "plan_converged_days": int(sum(bool(r["plan_converged"]) for r in mine)),
            "plan_messages": int(sum(r["plan_messages"] for r in mine)),
            # the drivers' side (ev.forecast: declared lets an early leaver leave short)
            "n_departures_short": int(sum(r.get("n_departures_short", 0) for r in mine)),
            "cumulative_energy_short_kwh": float(sum(r.get("energy_short_kwh", 0) for r in mine)),
            "cumulative_travel_unserved_kwh": float(
                sum(r.get("travel_unserved_kwh", 0) for r in mine)
            ),
            "n_periods_nadir_below_limit_delivered": int(
                sum(r.get("n_periods_nadir_below_limit_delivered", 0) for r in mine)
            ),
            "cumulative_penalty_away_gbp": float(sum(r["penalty_away_gbp"] for r in mine)),
        }
    return out


def plot_cumulative(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """Cumulative total revenue of each method over the days (the paper's Fig. reward c)."""
    methods: dict[str, dict[str, Any]] = {}
    for r in rows:
        entry = methods.setdefault(r["method"], {"seeds": {"": {}}, "learned": False})
        entry["seeds"][""][r["day"]] = r
    plot_methods(methods, sorted({r["day"] for r in rows}), path)


# ------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="scripts/evaluate",
        description="Evaluate policies (at their mean action, or POLICY@sample) on December "
        "test days.",
    )
    p.add_argument(
        "--scenario",
        default="config/scenarios/ieee33_train.yaml",
        help="scenario YAML (default: the training scenario, whose fleet the policies learned)",
    )
    p.add_argument(
        "--policy",
        required=True,
        help="comma-separated: policy.pt, ppo_policies.pt (either with @sample[:SEED[:SCALE]]: its "
        "sampled actions, the std times SCALE), oracle, admm (on the declarations), "
        "admm-mpc (admm re-planned hourly), admm-perfect (on the realised day), "
        "rule:uncoordinated, rule:price_following",
    )
    p.add_argument(
        "--days",
        default="december",
        help="a month (december; with --split train: january … november) or YYYY-MM-DD,…",
    )
    p.add_argument(
        "--split",
        default="test",
        choices=("test", "train"),
        help="test: December, where methods are reported; train: January-November, where a "
        "policy or setting may be chosen (never on December)",
    )
    p.add_argument("--out", default="runs/evaluation", help="output folder")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--resume",
        action="store_true",
        help="go on in an --out whose run was cut off: evaluate only the days it lacks",
    )
    return p


def run(args: argparse.Namespace, provider: DayAheadProvider | None = None) -> dict[str, Any]:
    """Every method on every day; the files written; the summary returned."""
    split = args.split
    days = parse_eval_days(args.days, split)
    scenario = load_scenario(args.scenario, dict(parse_override(s) for s in args.set))
    env = TsoDsoEvEnv(scenario, provider=provider, split=split, days=days)
    methods = [load_method(s, env.core) for s in args.policy.split(",") if s.strip()]
    if not methods:
        raise EvaluationError("--policy is empty: name at least one policy file or rule")
    out = Path(args.out)
    if (out / "evaluation.csv").exists() and not args.resume:
        raise EvaluationError(
            f"{out / 'evaluation.csv'} exists: pass another --out, or --resume to go on with "
            "the days it lacks (nothing is overwritten)"
        )
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = FolderLock(out)
    except FolderBusyError as exc:
        raise EvaluationError(
            f"{exc} (another scripts/evaluate): wait for it to finish, then --resume, or pass "
            "another --out (two at once would both write the days the folder lacks)"
        ) from None
    with lock:
        return _run_locked(args, scenario, env, methods, days, out)


def _run_locked(
    args: argparse.Namespace,
    scenario: dict[str, Any],
    env: TsoDsoEvEnv,
    methods: list[Method],
    days: list[dt.date],
    out: Path,
) -> dict[str, Any]:
    """``run``'s days and files, with ``out`` locked (nothing else writes it meanwhile)."""
    split = args.split
    rows = _resume(out) if args.resume else []
    done = {(r["method"], r["day"]) for r in rows}
    eval_csv = CsvAppender(out / "evaluation.csv", COLUMNS)
    freq_csv = CsvAppender(out / "frequency.csv", FREQ_COLUMNS)
    bar = tqdm(total=len(methods) * len(days), disable=args.no_progress, file=sys.stderr)
    try:
        for m in methods:
            for day in days:
                bar.set_description(f"{Path(m.name).name} {day}")
                if (m.name, day.isoformat()) not in done:
                    row, freq = evaluate_day(env.core, m, day)
                    rows.append(row)
                    # frequency first: a day in evaluation.csv has all its periods written
                    freq_csv.write_rows([[f[c] for c in FREQ_COLUMNS] for f in freq])
                    eval_csv.write_rows([[row[c] for c in COLUMNS]])
                bar.update(1)
    finally:
        bar.close()
        eval_csv.close()
        freq_csv.close()
    wanted = {(m.name, d.isoformat()) for m in methods for d in days}
    rows = [r for r in rows if (r["method"], r["day"]) in wanted]
    summary = {
        "scenario": scenario.get("name", ""),
        "feeder": scenario["dso"]["feeder"],
        "n_ev": env.core.fleet.n,
        "cohort_size": float(env.core.fleet.config.cohort_size),
        "split": split,
        "days": [d.isoformat() for d in days],
        "command": getattr(args, "command", "scripts/evaluate " + shlex.join(sys.argv[1:])),
        "methods": summarise(rows),
    }
    write_json(out / "summary.json", summary)
    plot_cumulative(rows, out / "cumulative_revenue.png")
    return summary


def _resume(out: Path) -> list[dict[str, Any]]:
    """The rows an interrupted run wrote; frequency rows of days it did not finish are dropped.

    An empty ``evaluation.csv`` is a run cut off before its first day (the header is written
    with the first row): nothing to keep."""
    path = out / "evaluation.csv"
    if not path.exists() or path.stat().st_size == 0:
        return []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames != list(COLUMNS):
            raise EvaluationError(
                f"{path} has other columns than this version writes: pass another --out"
            )
        rows = [typed_row(r) for r in reader]
    done = {(r["method"], r["day"]) for r in rows}
    freq_path = out / "frequency.csv"
    if freq_path.exists():
        with freq_path.open(newline="") as fh:
            keep = [r for r in csv.DictReader(fh) if (r["method"], r["day"]) in done]
        with freq_path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, FREQ_COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows(keep)
    return rows


def main(argv: Sequence[str] | None = None, provider: DayAheadProvider | None = None) -> int:
    """The CLI; 0 when done, 2 on bad input (one line naming it, nothing written)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.command = "scripts/evaluate " + shlex.join(argv)
    torch.set_num_threads(1)
    try:
        summary = run(args, provider)
    except (EvaluationError, ScenarioError) as exc:
        print(f"scripts/evaluate: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v["cumulative_total_gbp"] for k, v in summary["methods"].items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
