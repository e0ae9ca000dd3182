"""The learning report keeps the seeds of earlier sessions (runs kept under ``training/``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from tsodso_experiments import report

pytestmark = pytest.mark.fast


def _december(out: Path, name: str, total_gbp: float) -> None:
    d = out / "december" / name
    d.mkdir(parents=True)
    doc = {"methods": {"policy": {"cumulative_total_gbp": total_gbp}}}
    (d / "summary.json").write_text(json.dumps(doc))


def test_a_kept_seed_stays_beside_a_new_run_and_its_december_row_is_reused(
    tmp_path: Path, make_run: Callable[..., Path]
) -> None:
    runs, out = tmp_path / "runs", tmp_path / "report"
    new = make_run(runs, "r1", "dppo", 1, 3, "policy.pt")
    make_run(out / "training", "dppo-seed0", "dppo", 0, 3, None)  # from another checkout
    make_run(runs, "cut", "dppo", 2, 2, None)  # still going: named, left out
    _december(out, "dppo-seed0", 10.0)
    _december(out, "dppo-seed1", 30.0)
    argv = ["--runs", str(runs), "--out", str(out), "--evaluate", "--no-progress"]
    assert report.main(argv) == 0
    doc = json.loads((out / "summary.json").read_text())
    dppo = doc["algorithms"]["dppo"]
    assert dppo["seeds"] == [0, 1]
    assert dppo["test_revenue_gbp_per_seed"] == [10.0, 30.0]
    assert dppo["test_revenue_gbp"] == 20.0
    assert dppo["run_dirs"] == [str(out / "training" / "dppo-seed0"), str(new)]
    assert doc["not_finished"] == [str(runs / "cut")]
    assert (out / "training" / "dppo-seed1" / "metrics.csv").is_file()


def test_a_seed_in_the_runs_folder_wins_over_its_kept_copy(
    tmp_path: Path, make_run: Callable[..., Path]
) -> None:
    runs, out = tmp_path / "runs", tmp_path / "report"
    new = make_run(runs, "r0", "ppo", 0, 3, "ppo_policies.pt")
    make_run(out / "training", "ppo-seed0", "ppo", 0, 3, None)
    assert report.main(["--runs", str(runs), "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["algorithms"]["ppo"]["run_dirs"] == [str(new)]


def test_a_kept_seed_without_its_december_row_is_refused_with_the_fix(
    tmp_path: Path, make_run: Callable[..., Path]
) -> None:
    runs, out = tmp_path / "runs", tmp_path / "report"
    make_run(runs, "r1", "dppo", 1, 3, "policy.pt")
    kept = make_run(out / "training", "dppo-seed0", "dppo", 0, 3, None)
    _december(out, "dppo-seed1", 30.0)
    argv = ["--runs", str(runs), "--out", str(out), "--evaluate", "--no-progress"]
    with pytest.raises(SystemExit, match="kept run without its policy") as err:
        report.main(argv)
    assert f"evaluate the run's policy into {out / 'december' / 'dppo-seed0'}" in str(err.value)
    assert str(kept) in str(err.value)
    assert not (out / "summary.json").exists()
