"""Fixtures of the experiment tests: run folders as ``scripts/train`` leaves them."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

MakeRun = Callable[..., Path]


@pytest.fixture
def make_run() -> MakeRun:
    """``make_run(runs, name, algo, seed, rows, policy)``: a run folder with ``train.json`` (3
    iterations), ``rows`` rows of ``metrics.csv`` (reward 1 GBP each) and, unless ``policy`` is
    None, an empty policy file of that name (a finished run has 3 rows and a policy)."""

    def make(runs: Path, name: str, algo: str, seed: int, rows: int, policy: str | None) -> Path:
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

    return make
