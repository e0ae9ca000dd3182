"""The finished runs of a runs folder, as the report scripts loop over them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tsodso_experiments import finished_runs

pytestmark = pytest.mark.fast


def _run(runs: Path, name: str, algo: str, seed: int, rows: int, policy: str | None) -> Path:
    d = runs / name
    d.mkdir(parents=True)
    cfg = {"algo": algo, "seed": seed, "iterations": 3}
    (d / "train.json").write_text(json.dumps({"config": cfg, "command": "scripts/train"}))
    lines = ["iteration,reward_total_gbp,uploads,upload_bytes,wall_s"]
    lines += [f"{k + 1},1.0,120,1000,0.5" for k in range(rows)]
    (d / "metrics.csv").write_text("\n".join(lines) + "\n")
    if policy:
        (d / policy).write_bytes(b"")
    return d


def test_finished_runs_are_listed_by_algo_and_seed_and_the_others_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    la = _run(tmp_path, "a", "la-dppo", 1, 3, "policy.pt")
    ppo = _run(tmp_path, "b", "ppo", 0, 3, "ppo_policies.pt")
    cut = _run(tmp_path, "c", "dppo", 2, 2, None)  # cut off: a checkpoint, no policy
    assert finished_runs.main([str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines() == [
        f"la-dppo-seed1\t{la / 'policy.pt'}",
        f"ppo-seed0\t{ppo / 'ppo_policies.pt'}",
    ]
    assert f"{cut} has not finished; skipped" in err


def test_a_folder_without_runs_is_refused_with_the_fix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert finished_runs.main([str(tmp_path / "missing")]) == 2
    assert "holds no run folders" in capsys.readouterr().err
    assert finished_runs.main([str(tmp_path)]) == 2
