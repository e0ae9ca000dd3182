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
