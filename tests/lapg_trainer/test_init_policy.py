"""Fine-tuning (``train.init_policy``): a run's θ⁰, φ⁰ and observation norm are a policy file's,
in every learner and in the graph trainer, the file is recorded, and a file that does not fit
the run is one clear error before any day is solved."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from small_scenario import SCENARIO, SET_ARGS, TRAIN_DAYS

from ev_agents.checkpoint import load_policy, policy_sha256, save_policy
from ev_agents.network import ActorCritic
from ev_agents.observation import OBS_LAYOUT, OBSERVATIONS
from lapg_trainer.algos import IndependentLearner, SharedLearner
from lapg_trainer.config import TrainConfig
from lapg_trainer.coordinator import Coordinator
from lapg_trainer.train import main
from tso_node.schedules import DayAheadProvider

pytestmark = pytest.mark.fast

N = 3
IDS = [f"ev{i:04d}" for i in range(N)]
GROUPS = np.arange(N) % 2


def _policy_file(path: Path, layout=OBS_LAYOUT, hidden=(400, 300), seed=11) -> Path:
    """A policy unlike any seeded init, with a norm that has seen data."""
    pol = ActorCritic(layout, hidden, seed=seed, min_std=TrainConfig().min_std)
    pol.obs_norm.update(np.random.default_rng(seed).normal(3.0, 2.0, size=(40, len(layout))))
    meta = {"scenario": "test", "training_command": "test_init_policy"}
    return save_policy(path, pol, meta)


def _equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_every_learner_starts_from_the_file(tmp_path: Path) -> None:
    f = _policy_file(tmp_path / "start.pt")
    want = load_policy(f).state_dict()
    seeded = SharedLearner(OBS_LAYOUT, IDS, GROUPS, TrainConfig(algo="dppo", seed=0))
    assert not _equal(seeded.policy.state_dict(), want)
    cfg = TrainConfig(algo="la-dppo", seed=0, init_policy=str(f))
    shared = SharedLearner(OBS_LAYOUT, IDS, GROUPS, cfg)
    assert _equal(shared.policy.state_dict(), want)
    graph = Coordinator(OBS_LAYOUT, IDS, cfg, [dt.date(2016, 3, 2)])
    assert _equal(graph.policy.state_dict(), want)  # graph = offline from θ⁰ on
    ppo = IndependentLearner(OBS_LAYOUT, IDS, cfg.replace(algo="ppo"))
    for i in range(N):
        assert _equal(ppo.policy_of(i).state_dict(), want)


def test_a_file_that_does_not_fit_is_one_clear_error(tmp_path: Path) -> None:
    other_layout = _policy_file(tmp_path / "time.pt", layout=OBSERVATIONS["time"])
    with pytest.raises(ValueError, match=r"train.init_policy: .*does not extend.*ev.observation"):
        SharedLearner(OBS_LAYOUT, IDS, GROUPS, TrainConfig(seed=0, init_policy=str(other_layout)))
    small = _policy_file(tmp_path / "small.pt", hidden=(16, 8))
    with pytest.raises(ValueError, match=r"hidden_sizes \[16, 8\].*train.hidden_sizes"):
        IndependentLearner(OBS_LAYOUT, IDS, TrainConfig(algo="ppo", seed=0, init_policy=str(small)))


def test_a_run_of_a_wider_layout_starts_from_the_file_widened(tmp_path: Path) -> None:
    """A base policy starting a grid run acts and values exactly as the file does, and the new
    features' norm starts from their prior (the ±0.05 pu band around 1 pu)."""
    f = _policy_file(tmp_path / "base.pt")
    start = load_policy(f)
    grid = OBSERVATIONS["grid"]
    cfg = TrainConfig(algo="la-dppo", seed=0, init_policy=str(f))
    for learner in (
        SharedLearner(grid, IDS, GROUPS, cfg),
        Coordinator(grid, IDS, cfg, [dt.date(2016, 3, 2)]),
    ):
        wide = learner.policy
        assert wide.obs_layout == grid
        obs = np.random.default_rng(1).normal(3.0, 2.0, size=(32, len(OBS_LAYOUT)))
        volts = np.random.default_rng(2).uniform(0.9, 1.05, size=(32, 2))
        o, ow = obs.astype(np.float32), np.hstack([obs, volts]).astype(np.float32)
        np.testing.assert_array_equal(wide.mean_std(ow)[0], start.mean_std(o)[0])
        np.testing.assert_array_equal(wide.mean_std(ow)[1], start.mean_std(o)[1])
        with torch.no_grad():
            v_wide = wide.value(torch.from_numpy(ow))
            assert torch.equal(v_wide, start.value(torch.from_numpy(o)))
        np.testing.assert_array_equal(wide.obs_norm.mean[-2:].numpy(), [1.0, 1.0])
        np.testing.assert_allclose(wide.obs_norm.var[-2:].numpy(), [0.05**2] * 2)
        np.testing.assert_array_equal(wide.obs_norm.mean[:8].numpy(), start.obs_norm.mean.numpy())


def _argv(out: Path, *extra: str) -> list[str]:
    days = [d.isoformat() for d in TRAIN_DAYS]
    return [
        "--scenario", str(SCENARIO), *SET_ARGS, "--days", *days, "--out-dir", str(out),
        "--no-progress", "--episodes", "1", *extra,
    ]  # fmt: skip


def test_a_run_records_its_start_and_a_missing_file_starts_none(
    tmp_path: Path, provider: DayAheadProvider, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.pt"
    rc = main(_argv(tmp_path / "bad", "--set", f"train.init_policy={missing}"), provider)
    assert rc == 2
    err = capsys.readouterr().err
    assert "train.init_policy" in err and str(missing) in err
    assert not (tmp_path / "bad").exists()  # no run folder, no day solved
    f = _policy_file(tmp_path / "start.pt")
    assert main(_argv(tmp_path / "ok", "--set", f"train.init_policy={f}"), provider) == 0
    (run,) = (tmp_path / "ok").iterdir()
    info = json.loads((run / "train.json").read_text())
    assert info["init_policy_sha256"] == policy_sha256(f)
    assert info["config"]["init_policy"] == str(f)
    final = load_policy(run / "policy.pt")
    assert final.metadata["hyper_parameters"]["init_policy"] == str(f)
    # one update away from the file, not from the seeded init
    start = load_policy(f).state_dict()
    weights = [k for k in start if not k.startswith("obs_norm.")]  # the norm learns the days
    moved = max(float((final.state_dict()[k] - start[k]).abs().max()) for k in weights)
    assert 0.0 < moved < 0.05
    f.unlink()  # a resume builds the learner from the file before the checkpoint replaces it
    assert main(["--resume", str(run), "--episodes", "2", "--no-progress"], provider) == 2
    assert "train.init_policy" in capsys.readouterr().err
