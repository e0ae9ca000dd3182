"""``scripts/reproduce --quick``: the whole case-study pipeline, small, as a user runs it.

Real training (three iterations of each algorithm), real evaluation of every method on a
December day (oracle, ADMM, rules, the learned policies), the 69-bus scale step; then a run cut
off half-way (one evaluated method's rows removed) goes on from what it kept.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.full  # scripts/reproduce --quick, minutes

REPO = Path(__file__).resolve().parents[2]
DAYS = ["2016-12-01"]  # Plan.small's test day


def _reproduce(out: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [str(REPO / "scripts" / "reproduce"), "--quick", "--out", str(out), *args]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return proc


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce") / "quick"
    _reproduce(out)
    return out


def test_learning_step(quick: Path) -> None:
    summary = json.loads((quick / "learning" / "summary.json").read_text())["algorithms"]
    assert set(summary) == {"la-dppo", "dppo", "ppo"}
    for algo, s in summary.items():
        assert s["iterations"] == 3 and s["seeds"] == [0], algo
        assert math.isfinite(s["test_revenue_gbp"])
    # LA-DPPO uploads no more than DPPO, which uploads every agent every iteration
    assert summary["la-dppo"]["uploads"] <= summary["dppo"]["uploads"] == 3 * 120
    for fig in ("reward_curves.png", "communication_rounds.png"):
        assert (quick / "learning" / fig).stat().st_size > 10_000


def test_evaluation_step(quick: Path) -> None:
    doc = json.loads((quick / "evaluation" / "summary.json").read_text())
    assert doc["days"] == DAYS
    methods = doc["methods"]
    want = {"la-dppo", "dppo", "ppo", "oracle", "admm"}
    assert want | {"rule:price_following", "rule:uncoordinated"} <= set(methods)
    oracle = methods["oracle"]["cumulative_total_gbp"]
    for name, m in methods.items():  # the oracle is an upper bound of every method
        assert m["cumulative_total_gbp"] <= oracle + 1e-6 * abs(oracle), name
    assert set(doc["paper_ratios"]) <= set(doc["ratios"])  # ours beside every paper ratio
    rows = _rows(quick / "evaluation" / "comparison.csv")
    assert {r["day"] for r in rows} == set(DAYS)
    for name in ("la-dppo-ieee33-120ev-seed0", "oracle"):
        day = quick / "evaluation" / f"day-{DAYS[0]}-{name}"
        assert len(_rows(day / "day.csv")) == 96 * 2  # ticks x station groups
        assert (day / "ev_schedule.png").is_file() and (day / "f_v_profile.png").is_file()


def test_scale_step(quick: Path) -> None:
    table = {(r["feeder"], int(r["n_ev"])): r for r in _rows(quick / "scale" / "revenue_big.csv")}
    assert set(table) == {("ieee33", 120), ("ieee69", 120)}
    for r in table.values():
        assert int(r["days"]) == len(DAYS)
        parts = sum(float(r[f"cumulative_{k}_revenue_gbp"]) for k in ("fr", "p", "q"))
        total = parts - float(r["cumulative_penalty_gbp"])
        assert float(r["cumulative_total_gbp"]) == pytest.approx(total, rel=1e-9, abs=1e-6)
        assert float(r["paper_total_gbp"]) == 960.9
    days = _rows(quick / "scale" / "revenue_big_days.csv")
    assert len(days) == 2 * len(DAYS) and {d["day"] for d in days} == set(DAYS)
    summary = json.loads((quick / "scale" / "summary.json").read_text())
    assert summary["transfer"] == []  # --quick runs no oracle on the 69-bus feeder
    fig = summary["figures"]
    assert fig["feeder"] == "ieee69" and 0 <= fig["critical_period"] < 96
    for name in ("big_sum.png", "big_cs.png", "big_freq.png", "revenue_big.md"):
        assert (quick / "scale" / name).stat().st_size > 0


def test_cut_off_run_goes_on(quick: Path) -> None:
    """One method of one evaluation removed: the rerun evaluates just it; no retraining."""
    policies = sorted((quick / "runs").glob("*/*policies.pt")) + sorted(
        (quick / "runs").glob("*/policy.pt")
    )
    stamps = {p: p.stat().st_mtime_ns for p in policies}
    folder = quick / "scale" / "ieee69-120ev"
    rows = _rows(folder / "evaluation.csv")
    kept = [r for r in rows if r["method"] != "rule:price_following"]
    assert 0 < len(kept) < len(rows)
    with (folder / "evaluation.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(kept)
    (quick / "scale" / "revenue_big.csv").unlink()
    proc = _reproduce(quick, "--only", "learning,scale")
    assert "scripts/train" not in proc.stdout  # every run was finished: none retrained
    assert {p: p.stat().st_mtime_ns for p in policies} == stamps
    again = _rows(folder / "evaluation.csv")
    assert sorted((r["method"], r["day"]) for r in again) == sorted(
        (r["method"], r["day"]) for r in rows
    )
    assert (quick / "scale" / "revenue_big.csv").is_file()


def test_unknown_step_is_one_clear_error(tmp_path: Path) -> None:
    cmd = [str(REPO / "scripts" / "reproduce"), "--only", "learnin", "--out", str(tmp_path)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert "unknown step(s) learnin; choose from learning, evaluation, scale" in proc.stderr
    assert not any(tmp_path.iterdir())
