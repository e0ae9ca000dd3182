"""The communication-reward front from run folders (tsodso_experiments.front)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tsodso_experiments import front

pytestmark = pytest.mark.fast


def _run(folder: Path, name: str, uploads: list[int], forced: list[int], reward: list[float]):
    d = folder / "training" / name
    d.mkdir(parents=True)
    with (d / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["iteration", "reward_total_gbp", "uploads", "forced", "upload_bytes"])
        for k, (u, f, r) in enumerate(zip(uploads, forced, reward, strict=True)):
            w.writerow([k + 1, r, u, f, 1000 * u])


def test_front_means_seeds_and_finds_the_non_dominated_settings(tmp_path: Path) -> None:
    lazy, lazier, anchors = tmp_path / "S2", tmp_path / "Sinf", tmp_path / "anchors"
    _run(lazy, "la-dppo-seed0", [40, 40, 40], [30, 30, 30], [0.0, 10.0, 20.0])
    _run(lazy, "la-dppo-seed1", [44, 44, 44], [36, 36, 36], [0.0, 10.0, 22.0])
    _run(lazier, "la-dppo-seed0", [8, 8, 8], [0, 0, 0], [0.0, 5.0, 15.0])
    _run(anchors, "dppo-seed0", [120, 120, 120], [0, 0, 0], [0.0, 10.0, 25.0])
    _run(anchors, "ppo-seed0", [120, 120, 120], [0, 0, 0], [0.0, 1.0, 5.0])
    _run(anchors, "la-dppo-seed0", [1, 1, 1], [0, 0, 0], [99.0, 99.0, 99.0])  # not an anchor
    out = tmp_path / "front"
    argv = ["--points", str(lazy), str(lazier), "--anchors", str(anchors), "--last", "1"]
    assert front.main([*argv, "--out", str(out)]) == 0
    doc = json.loads((out / "front.json").read_text())
    by = {r["setting"]: r for r in doc["settings"]}
    assert set(by) == {"S2", "Sinf", "dppo", "ppo"}
    s2 = by["S2"]
    assert s2["uploads_per_iteration"] == pytest.approx(42.0)
    assert s2["reward_gbp"] == pytest.approx(21.0) and s2["reward_gbp_min"] == 20.0
    assert s2["forced_share"] == pytest.approx((30 / 40 + 36 / 44) / 2)
    assert s2["uploads_over_dppo"] == pytest.approx(42 / 120)
    assert s2["reward_over_dppo"] == pytest.approx(21 / 25)
    assert by["Sinf"]["selected_share"] == 1.0
    # ppo uploads as much as dppo for less reward: dominated; the others trade uploads for reward
    assert doc["non_dominated"] == ["Sinf", "S2", "dppo"]
    assert (out / "front.png").stat().st_size > 5000
    assert front.main(["--points", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert front.main([*argv, "--last", "0", "--out", str(out)]) == 2


def test_the_paired_ratio_compares_each_seed_with_dppos_seed_of_the_same_days(
    tmp_path: Path,
) -> None:
    """Seed 1's days pay twice seed 0's: each seed at 90 % of DPPO's is 0.9 paired, while the
    ratio of the means mixes the seeds (and a seed DPPO lacks is left out of the pairing)."""
    s, anchors = tmp_path / "S4", tmp_path / "anchors"
    _run(s, "la-dppo-seed0", [10], [5], [90.0])
    _run(s, "la-dppo-seed1", [10], [5], [180.0])
    _run(s, "la-dppo-seed2", [10], [5], [1.0])  # no DPPO seed 2: not paired
    _run(anchors, "dppo-seed0", [120], [0], [100.0])
    _run(anchors, "dppo-seed1", [120], [0], [200.0])
    out = tmp_path / "front"
    assert front.main(["--points", str(s), "--anchors", str(anchors), "--out", str(out)]) == 0
    by = {r["setting"]: r for r in json.loads((out / "front.json").read_text())["settings"]}
    assert by["S4"]["reward_over_dppo_paired"] == pytest.approx(0.9)
    assert by["S4"]["reward_over_dppo_paired_min"] == pytest.approx(0.9)
    assert by["S4"]["reward_over_dppo"] == pytest.approx((271 / 3) / 150)
    assert by["dppo"]["reward_over_dppo_paired"] == pytest.approx(1.0)
    with (out / "front.csv").open(newline="") as fh:
        assert float(next(csv.DictReader(fh))["reward_over_dppo_paired_max"]) == pytest.approx(0.9)


def test_stability_finds_the_losing_blocks_after_the_start() -> None:
    """Blocks of 20 from iteration 200: a run that loses money for 20 iterations at 300 has one
    losing block, the worst mean is that block's; a loss in the first 200 does not count."""
    import numpy as np

    reward = np.full(400, 100.0)
    reward[:50] = -500.0  # the start
    reward[300:320] = -40.0
    out = front.stability(reward)
    assert out == {"worst_block_gbp": -40.0, "losing_blocks": 1.0}
    assert front.stability(np.zeros(150))["losing_blocks"] == 0.0
