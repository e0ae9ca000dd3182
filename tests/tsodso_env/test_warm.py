"""``python -m tsodso_env.warm``: the day-ahead cache of a scenario's days, in processes."""

from __future__ import annotations

import datetime as dt
import json
import os
import subprocess
import sys

import pytest
from small_scenario import OVERRIDES, SCENARIO, SET_ARGS

from dso_node.profiles import parse_days
from tso_node.schedules import DayAheadProvider
from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv
from tsodso_env.warm import day_state

pytestmark = pytest.mark.fast


def _warm(tmp_path, *args: str) -> dict:
    env = {"TSODSO_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run(
        [sys.executable, "-m", "tsodso_env.warm", "--scenario", str(SCENARIO), *args],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


DAYS = "2016-12-01,2016-12-02"


def test_every_day_is_solved_once_then_found_warm(tmp_path) -> None:
    """TSODSO_CACHE_DIR names the cache; the trainer finds the days warm there, and a second
    warm naming the same folder with --cache-dir solves nothing (one solve of the days, shared:
    the day-ahead commitment is this file's cost)."""
    args = ["--split", "test", "--days", DAYS, "--no-progress", *SET_ARGS]
    first = _warm(tmp_path, *args, "--jobs", "2")
    assert first["days"] == 2 and first["warm_before"] == 0
    assert first["solved"] + first["infeasible"] == 2 and first["cold_left"] == 0
    assert first["solved"] >= 1 and first["cache_dir"] == str(tmp_path / "cache")
    # the trainer finds them warm (lapg_trainer.train reads them with day_state: same keys,
    # same cache folder)
    scenario = load_scenario(SCENARIO, OVERRIDES)
    provider = DayAheadProvider.from_scenario(scenario, cache_dir=tmp_path / "cache")
    env = TsoDsoEvEnv(scenario, provider=provider, split="test")
    days = [dt.date.fromisoformat(d) for d in DAYS.split(",")]
    assert sum(day_state(env, d) == "warm" for d in days) == first["solved"]
    # --cache-dir names the folder (here the same one, moved under another name so that the
    # environment variable cannot be what finds it)
    (tmp_path / "cache").rename(tmp_path / "elsewhere")
    second = _warm(tmp_path, *args, "--jobs", "1", "--cache-dir", str(tmp_path / "elsewhere"))
    assert second["cache_dir"] == str(tmp_path / "elsewhere")
    assert second["solved"] == 0 and second["warm_before"] == first["solved"]


def test_days_by_month_name_or_date_and_one_clear_error_otherwise() -> None:
    """--days november is its 30 training days, as scripts/evaluate reads it; a month of the
    other split, or a word that is neither, is one error naming it."""
    nov = parse_days("November", "train")
    assert sorted(nov) == [dt.date(2016, 11, k) for k in range(1, 31)]
    assert parse_days("december", "all") == [dt.date(2016, 12, k) for k in range(1, 32)]
    assert parse_days(DAYS, "test") == [dt.date(2016, 12, 1), dt.date(2016, 12, 2)]
    with pytest.raises(ValueError, match="december has no train days"):
        parse_days("december", "train")
    with pytest.raises(ValueError, match="day 'nov' is not YYYY-MM-DD"):
        parse_days("nov", "train")


def test_a_bad_split_is_one_clear_error(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "tsodso_env.warm", "--split", "june"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "invalid choice: 'june'" in proc.stderr


@pytest.mark.full  # a commitment, a re-plan and a subprocess: about 20 s
def test_under_firm_fr_a_day_is_warm_with_its_re_plan(tmp_path) -> None:
    """ev.fr_delivery: firm: warm solves the first round and the re-plan with the EVs' offers,
    day_state calls the day warm only then, and an episode on it solves nothing more."""
    firm = ["--set", "ev.fr_delivery=firm"]
    args = ["--split", "test", "--days", "2016-12-01", "--no-progress", *SET_ARGS, *firm]
    scenario = load_scenario(SCENARIO, {**OVERRIDES, "ev.fr_delivery": "firm"})
    provider = DayAheadProvider.from_scenario(scenario, cache_dir=tmp_path / "cache")
    env = TsoDsoEvEnv(scenario, provider=provider, split="test")
    day = dt.date(2016, 12, 1)
    env.core.provider.schedule(env.core.fleet.day_ahead(day), day, env.core.n_ticks)
    assert day_state(env, day) == "cold"  # the first round alone is not enough
    out = _warm(tmp_path, *args, "--jobs", "1")
    assert out["warm_before"] == 0 and out["solved"] == 1 and out["cold_left"] == 0
    fresh = DayAheadProvider.from_scenario(scenario, cache_dir=tmp_path / "cache")
    env = TsoDsoEvEnv(scenario, provider=fresh, split="test")
    assert day_state(env, day) == "warm"
    env.core.reset_arrays(day=day)
    assert fresh.n_solves == 0 and fresh.n_replans == 0
