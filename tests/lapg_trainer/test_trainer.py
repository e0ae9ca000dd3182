"""The offline trainer end to end on a small scenario: outputs, determinism, resume, Ctrl-C."""

from __future__ import annotations

import csv
import datetime as dt
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from small_scenario import ROOT, SCENARIO, SET_ARGS, TRAIN_DAYS
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from ev_agents.checkpoint import load_policy
from lapg_trainer.train import METRICS, TIMING, main
from tso_node.schedules import DayAheadProvider
from tsodso_core.scenario import load_scenario

pytestmark = pytest.mark.fast

DAYS = [d.isoformat() for d in TRAIN_DAYS]


def _train(out: Path, provider: DayAheadProvider, *extra: str) -> tuple[int, Path]:
    argv = [
        "--scenario",
        str(SCENARIO),
        *SET_ARGS,
        "--days",
        *DAYS,
        "--out-dir",
        str(out),
        "--no-progress",
        *extra,
    ]
    rc = main(argv, provider=provider)
    runs = sorted(out.iterdir(), key=lambda p: p.stat().st_mtime)
    return rc, runs[-1]


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


def _events(run: Path) -> dict[str, list[tuple[int, float]]]:
    """(step, value) of every scalar tag in the run's tb/, as TensorBoard's own reader sees them."""
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def _final_state(run: Path, algo: str) -> dict[str, torch.Tensor]:
    if algo == "ppo":
        return torch.load(run / "ppo_policies.pt", weights_only=True)["state_dict"]
    return load_policy(run / "policy.pt").state_dict()


def _equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_run_folder_outputs(tmp_path: Path, provider: DayAheadProvider) -> None:
    rc, run = _train(
        tmp_path, provider, "--episodes", "3", "--seed", "4", "--checkpoint-every", "2"
    )
    assert rc == 0
    rows = _rows(run)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    with (run / "metrics.csv").open() as fh:
        assert next(csv.reader(fh)) == list(METRICS)
    assert {r["day"] for r in rows} <= set(DAYS)
    assert all(int(r["uploads"]) + int(r["skipped"]) == 8 for r in rows)
    assert int(rows[0]["uploads"]) == 8 and int(rows[0]["upload_bytes"]) > 8 * 4 * 200_000
    policy = load_policy(run / "policy.pt")
    meta = policy.metadata
    assert meta["seed"] == 4 and meta["algo"] == "la-dppo" and meta["iterations"] == 3
    assert meta["training_command"].startswith("scripts/train --scenario")
    assert meta["hyper_parameters"]["actor_lr"] == 1e-3
    events = _events(run)
    assert {"reward_mean_per_ev_gbp", "uploads", "approx_kl", "threshold"} <= set(events)
    assert all([s for s, _ in v] == [1, 2, 3] for v in events.values())
    assert [v for _, v in events["uploads"]] == [float(r["uploads"]) for r in rows]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["uploads"] == sum(int(r["uploads"]) for r in rows)
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    assert ckpt["iteration"] == 3 and "agents" in ckpt["learner"]
    resolved = load_scenario(run / "config.yaml")
    assert resolved["train"]["iterations"] == 3 and resolved["n_ticks"] == 16


def test_same_seed_same_run(tmp_path: Path, provider: DayAheadProvider) -> None:
    runs = [
        _train(tmp_path / str(k), provider, "--episodes", "3", "--seed", str(s))[1]
        for k, s in enumerate((9, 9, 10))
    ]
    assert _rows(runs[0]) == _rows(runs[1])
    assert _equal(_final_state(runs[0], "la-dppo"), _final_state(runs[1], "la-dppo"))
    assert not _equal(_final_state(runs[0], "la-dppo"), _final_state(runs[2], "la-dppo"))


@pytest.mark.parametrize("algo", ["la-dppo", "ppo"])
def test_resume_equals_uninterrupted(tmp_path: Path, provider: DayAheadProvider, algo: str) -> None:
    common = ["--algo", algo, "--seed", "6", "--checkpoint-every", "2"]
    rc, whole = _train(tmp_path / "whole", provider, *common, "--episodes", "5")
    assert rc == 0
    rc, part = _train(tmp_path / "part", provider, *common, "--episodes", "3")
    assert rc == 0
    assert main(["--resume", str(part), "--episodes", "5", "--no-progress"], provider) == 0
    assert _rows(part) == _rows(whole)
    assert _equal(_final_state(part, algo), _final_state(whole, algo))
    a = torch.load(whole / "checkpoint.pt", weights_only=True)["learner"]
    b = torch.load(part / "checkpoint.pt", weights_only=True)["learner"]
    if algo == "la-dppo":
        assert torch.equal(a["agents"]["memory_actor"], b["agents"]["memory_actor"])
        assert torch.equal(a["server"]["aggregate_actor"], b["server"]["aggregate_actor"])


@pytest.mark.full
def test_the_kl_guard_lowers_the_rate_logs_it_and_resumes_with_it(
    tmp_path: Path, provider: DayAheadProvider
) -> None:
    # every step moves the policy by more than 2·1e-9 nats, so each one divides the rate by 1.5
    common = ["--seed", "6", "--checkpoint-every", "2", "--set", "train.target_kl=1e-9"]
    _, whole = _train(tmp_path / "whole", provider, *common, "--episodes", "4")
    rates = [float(r["actor_lr"]) for r in _rows(whole)]
    assert rates == pytest.approx([1e-3 / 1.5**k for k in range(4)])
    _, part = _train(tmp_path / "part", provider, *common, "--episodes", "2")
    with (part / "metrics.csv").open() as fh:  # as a run logged before the column existed
        old = [{k: v for k, v in r.items() if k != "actor_lr"} for r in csv.DictReader(fh)]
    with (part / "metrics.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, [c for c in METRICS if c != "actor_lr"], lineterminator="\n")
        w.writeheader()
        w.writerows(old)
    assert main(["--resume", str(part), "--episodes", "4", "--no-progress"], provider) == 0
    rows = _rows(part)
    assert [r["actor_lr"] for r in rows[:2]] == ["", ""]
    assert [float(r["actor_lr"]) for r in rows[2:]] == pytest.approx(rates[2:])
    assert _equal(_final_state(part, "la-dppo"), _final_state(whole, "la-dppo"))


def test_a_run_from_before_a_setting_resumes_with_what_it_trained_with() -> None:
    from lapg_trainer.config import BEFORE_DECLARED, TrainConfig, as_trained

    cfg = TrainConfig(seed=0)  # today's defaults: the guard and the bound term on
    assert cfg.target_kl == 0.01 and cfg.mean_bound_coef == 1.0
    old = as_trained(cfg, {"actor_lr": 1e-3})  # a train.json config written before both
    assert (old.target_kl, old.mean_bound_coef) == (0.0, 0.0) == tuple(BEFORE_DECLARED.values())
    assert as_trained(cfg, cfg.to_dict()) == cfg  # one that names them keeps its values
    assert as_trained(cfg.replace(target_kl=0.05), {"target_kl": 0.05}).target_kl == 0.05


@pytest.mark.full
def test_resume_after_logging_past_the_checkpoint_shows_each_step_once(
    tmp_path: Path, provider: DayAheadProvider
) -> None:
    common = ["--seed", "6", "--checkpoint-every", "2"]
    _, whole = _train(tmp_path / "whole", provider, *common, "--episodes", "4")
    _, part = _train(tmp_path / "part", provider, *common, "--episodes", "2")
    at_2 = (part / "checkpoint.pt").read_bytes()
    assert main(["--resume", str(part), "--episodes", "3", "--no-progress"], provider) == 0
    (part / "checkpoint.pt").write_bytes(at_2)  # as if stopped after logging 3, unsaved
    assert main(["--resume", str(part), "--episodes", "4", "--no-progress"], provider) == 0
    assert len(list((part / "tb").glob("events.out.tfevents.*"))) == 3
    got, want = _events(part), _events(whole)
    assert [s for s, _ in got["uploads"]] == [1, 2, 3, 4]
    same = ("reward_total_gbp", "uploads", "threshold", "actor_loss")
    assert {t: got[t] for t in same} == {t: want[t] for t in same}


def test_warm_only_uses_cached_days(tmp_path: Path, provider: DayAheadProvider) -> None:
    _train(tmp_path / "a", provider, "--episodes", "1")  # the four days are cached now
    rc, run = _train(
        tmp_path / "b", provider, "--episodes", "1", "--warm-only", "--days", *DAYS, "2016-07-01"
    )
    assert rc == 0
    assert json.loads((run / "train.json").read_text())["days"] == DAYS
    empty = DayAheadProvider.from_scenario(load_scenario(SCENARIO), cache_dir=tmp_path / "e")
    argv = [
        "--scenario",
        str(SCENARIO),
        *SET_ARGS,
        "--days",
        *DAYS,
        "--warm-only",
        "--out-dir",
        str(tmp_path / "c"),
        "--no-progress",
    ]
    assert main(argv, provider=empty) == 2
    assert not (tmp_path / "c").exists()  # no run folder for a run that cannot start


def test_bad_input_is_one_clear_error(
    tmp_path: Path, provider: DayAheadProvider, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "x").mkdir()
    rc = main(
        ["--scenario", str(SCENARIO), "--days", "2016-12-07", "--out-dir", str(tmp_path / "x")],
        provider,
    )
    assert rc == 2 and "not a training day" in capsys.readouterr().err
    assert main(["--resume", str(tmp_path)], provider) == 2


def test_sigint_writes_a_checkpoint_and_resumes(
    tmp_path: Path, cache_dir: Path, provider: DayAheadProvider
) -> None:
    _train(tmp_path / "warm", provider, "--episodes", "1")  # days cached for the subprocess
    src = ROOT / "ros_ws" / "src"
    env = {
        **os.environ,
        "TSODSO_CACHE_DIR": str(cache_dir),
        "PYTHONPATH": os.pathsep.join(str(p) for p in sorted(src.iterdir()) if p.is_dir()),
    }
    out = tmp_path / "runs"
    cmd = [
        sys.executable,
        "-m",
        "lapg_trainer.train",
        "--scenario",
        str(SCENARIO),
        *SET_ARGS,
        "--days",
        *DAYS,
        "--episodes",
        "100000",
        "--out-dir",
        str(out),
        "--no-progress",
        "--warm-only",
    ]
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            metrics = list(out.glob("*/metrics.csv"))
            if metrics and len(metrics[0].read_text().splitlines()) >= 3:
                break
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    run = metrics[0].parent
    done = torch.load(run / "checkpoint.pt", weights_only=True)["iteration"]
    assert done == len(_rows(run)) >= 2
    assert main(["--resume", str(run), "--episodes", str(done + 1), "--no-progress"], provider) == 0
    assert len(_rows(run)) == done + 1


def test_days_parse_ranges() -> None:
    from lapg_trainer.train import parse_days

    assert parse_days(["2016-01-30:2016-02-01", "2016-03-02"]) == [
        dt.date(2016, 1, 30),
        dt.date(2016, 1, 31),
        dt.date(2016, 2, 1),
        dt.date(2016, 3, 2),
    ]
