"""Training through the live graph: TSO, DSO, learning EV hosts and the lapg_trainer node.

ROS = offline: for a fixed seed, iterations through the graph take the same upload decisions
and reach the same parameters (max abs difference ≤ 1e-6) as the offline trainer on the same
days, with the day-ahead schedules the graph's TSO solved (one cache), under a KL-guarded rate
(the hosts measure each step's KL, the trainer sets the next rate from it); also while a forger on
the domain uploads poisoned innovations and reports in a host's name (run.security: signed
rejects them all, counted by cause in train_summary.json). A host killed mid-run
misses its reports: the trainer goes on at its deadline and counts that host's agents skipped.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from graphutil import processes_mentioning, wait_until

pytestmark = pytest.mark.graph
REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "config" / "scenarios" / "ieee33_train.yaml"
DAYS = "[2016-03-02, 2016-06-07]"
SMALL = ("--set", "n_ticks=16", "--set", "ev.n_ev=8", "--set", f"train.days={DAYS}")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


# Under ev.forecast: declared the home EVs leave inside the 16 ticks (00:15-01:45 declared), so
# the realised day deviates from the declarations the hosts and the TSO hold.
DECLARED = (
    "--set",
    "ev.forecast=declared",
    "--set",
    "ev.fleet.home.departure_h={mean: 1.0, std: 0.5, low: 0.25, high: 1.75}",
)


FORGER = Path(__file__).with_name("forger.py")


@pytest.mark.fast  # the fast tier's training through the graph
def test_graph_training_equals_offline(
    launch, ros_domain: int, tmp_path: Path, monkeypatch
) -> None:
    """Under ev.forecast: declared, the default (``perfect`` only hands the TSO another plan;
    the offline side of that is tests/tsodso_experiments/test_perfect_reproduces.py)."""
    from ev_agents.checkpoint import load_policy
    from lapg_trainer.config import TrainConfig
    from lapg_trainer.train import Trainer, make_env
    from tso_node.schedules import DayAheadProvider
    from tsodso_core.scenario import load_scenario

    monkeypatch.setenv("TSODSO_CACHE_DIR", str(tmp_path / "cache"))
    torch.set_num_threads(1)  # as every node and the trainer CLI: float32 rounding depends on it
    n_iter = 4
    # meanwhile a forger uploads poison in ev_host_home's name
    from edge_runs import Proc

    from tsodso_core.signing import UNSIGNED, WRONG_KEY, init_keystore

    init_keystore(tmp_path / "forger_keys", ["forger"])
    argv = [sys.executable, "-u", str(FORGER), "--impersonate", "ev_host_home"]
    argv += ["--key", f"{tmp_path / 'forger_keys'},forger"]
    forger = Proc(argv, dict(os.environ), tmp_path / "forger.log")
    # a target KL so small that every step's KL exceeds twice it: the rate falls by 1.5 a step
    guard = ("--set", "train.target_kl=1e-7")
    run = launch(
        str(SCENARIO), "--mode", "train", "--iterations", str(n_iter), *SMALL, *DECLARED, *guard
    )
    try:
        assert run.wait(400) == 0, run.output
    finally:
        forger.stop()
    sent = json.loads(forger.last_line())
    assert sent["unsigned"] >= 1 and sent["wrong_key"] >= 1 and sent["reports"] >= 1, sent
    assert sent["accepted"] == 0, sent
    summary = json.loads((run.run_dir() / "train_summary.json").read_text())
    causes = {(r["host"], r["cause"]) for r in summary["rejected"]}
    assert {("ev_host_home", UNSIGNED), ("ev_host_home", WRONG_KEY)} <= causes, causes
    run_dir = run.run_dir()
    rows = _rows(run_dir / "metrics.csv")
    assert [int(r["iteration"]) for r in rows] == list(range(n_iter))
    assert all(int(r["hosts_reported"]) == 2 for r in rows)
    assert all(int(r["upload_bytes"]) > 0 for r in rows if int(r["uploads"]))
    graph = load_policy(run_dir / "policy.pt")

    # The offline trainer, same resolved scenario, same days, same cached schedules.
    scenario = load_scenario(run_dir / "config.yaml")
    cfg = TrainConfig.from_section(scenario["train"], scenario["seed"])
    days = [dt.date.fromisoformat(str(d)) for d in scenario["train"]["days"]]
    provider = DayAheadProvider.from_scenario(scenario, cache_dir=tmp_path / "cache")
    env = make_env(scenario, days, provider)
    fleet = env.core.fleet  # the realised days are not their declarations
    assert scenario["ev"]["forecast"] == "declared"
    assert any(
        not np.array_equal(fleet.day(d).connected[:16], fleet.declared_day(d).connected[:16])
        for d in days
    )
    trainer = Trainer(scenario, cfg, tmp_path / "offline", days, env, "test", progress=False)
    decisions: list[list[str]] = []
    select = trainer.learner.agents.select

    def recording(*args, **kw):
        sel = select(*args, **kw)
        ids = env.core.agent_ids
        decisions.append([ids[i] for i in np.flatnonzero(sel.upload.numpy())])
        return sel

    trainer.learner.agents.select = recording
    offline_rows = [trainer.step() for _ in range(n_iter)]
    assert [r["day"] for r in offline_rows] == [r["day"] for r in rows]
    # the same rate each step, falling; the KL each host measured of the step before adds up
    # to the offline trainer's
    rates = [float(r["actor_lr"]) for r in rows]
    np.testing.assert_allclose(rates, [r["actor_lr"] for r in offline_rows], rtol=1e-12)
    np.testing.assert_allclose(rates, [1e-3 / 1.5**k for k in range(n_iter)], rtol=1e-12)
    assert rows[0]["last_step_kl"] == ""
    kls = [float(r["last_step_kl"]) for r in rows[1:]]
    np.testing.assert_allclose(kls, [r["approx_kl"] for r in offline_rows[:-1]], rtol=1e-4)
    assert decisions == [r["uploaded_agents"].split() for r in rows]
    offline = trainer.learner.policy.state_dict()
    worst = max(float((graph.state_dict()[k] - v).abs().max()) for k, v in offline.items())
    assert worst <= 1e-6, worst
    assert any(int(r["skipped"]) for r in rows)  # LAPG skipped uploads along the way
    assert torch.equal(graph.obs_norm.count, trainer.learner.policy.obs_norm.count)


@pytest.mark.full
def test_a_host_that_misses_its_reports_counts_as_skipped(
    launch, ros_domain: int, tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setenv("TSODSO_CACHE_DIR", str(tmp_path / "cache"))
    run = launch(
        str(SCENARIO),
        "--mode",
        "train",
        "--iterations",
        "6",
        *SMALL,
        "--set",
        "run.dispatch_deadline_s=0.3",
        "--set",
        "train.upload_deadline_s=4.0",
    )
    # (tick 0 of each iteration still waits run's default 5 s for hosts rebuilding their day)

    def metrics_rows() -> list[dict[str, str]]:
        path = next(run.out_dir.glob("*/metrics.csv"), None) if run.out_dir.exists() else None
        return _rows(path) if path is not None else []

    assert wait_until(
        lambda: run.proc.poll() is not None or len(metrics_rows()) >= 2,
        300,
        lambda: time.sleep(0.1),
    ), "no iterations through the graph"
    assert run.proc.poll() is None, run.output
    [pid] = processes_mentioning("__node:=ev_host_office", str(run.out_dir))
    os.killpg(os.getpgid(pid), signal.SIGKILL)
    killed_after = len(metrics_rows())
    assert run.wait(300) == 0, run.output
    from tsodso_core.fleet import fleet_from_scenario
    from tsodso_core.scenario import load_scenario

    fleet = fleet_from_scenario(load_scenario(run.run_dir() / "config.yaml"))
    office = {fleet.agent_ids[i] for i in fleet.station_indices("office")}
    rows = metrics_rows()
    assert len(rows) == 6
    before = rows[: max(killed_after - 1, 0)]
    assert all(int(r["hosts_reported"]) == 2 for r in before), before
    after = rows[killed_after + 1 :]
    assert after, "the run ended before the kill took effect"
    for r in after:
        assert int(r["hosts_reported"]) == 1
        assert int(r["skipped"]) >= 4  # the office host's four agents, and maybe others
        assert not office & set(r["uploaded_agents"].split())


@pytest.mark.full
def test_a_killed_trainer_resumes_from_its_checkpoint(
    launch, ros_domain: int, tmp_path: Path, monkeypatch
) -> None:
    """Kill the trainer after a checkpoint (every 2 iterations); --resume goes on from there.

    The metrics rows after the checkpoint are dropped and run again, so every iteration is
    in metrics.csv once."""
    monkeypatch.setenv("TSODSO_CACHE_DIR", str(tmp_path / "cache"))
    args = ("--mode", "train", "--iterations", "5", *SMALL, "--set", "train.checkpoint_every=2")
    run = launch(str(SCENARIO), *args)

    def rows_now() -> list[dict[str, str]]:
        path = next(run.out_dir.glob("*/metrics.csv"), None) if run.out_dir.exists() else None
        return _rows(path) if path is not None else []

    assert wait_until(
        lambda: run.proc.poll() is not None or len(rows_now()) >= 3, 300, lambda: time.sleep(0.05)
    ), "no iterations through the graph"
    assert run.proc.poll() is None, run.output
    run_dir = run.run_dir_guess()
    [pid] = processes_mentioning("__node:=lapg_trainer", str(run.out_dir))
    os.kill(pid, signal.SIGKILL)
    assert run.wait(120) != 0  # a required node died: the launcher stops the run
    assert (run_dir / "trainer_checkpoint.pt").is_file()
    again = launch(str(SCENARIO), "--resume", str(run_dir), *args)
    assert again.wait(300) == 0, again.output
    rows = _rows(run_dir / "metrics.csv")
    assert [int(r["iteration"]) for r in rows] == list(range(5))  # none twice, none missing
    import re

    resumed = re.search(r"resumed from \S+ at iteration (\d+)", again.output)
    assert resumed and int(resumed.group(1)) in (2, 4), again.output  # a checkpoint's iteration
    assert (run_dir / "policy.pt").is_file()
