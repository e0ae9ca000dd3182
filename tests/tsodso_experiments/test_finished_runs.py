"""The finished runs of a runs folder, as the report scripts loop over them."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tsodso_experiments import finished_runs

pytestmark = pytest.mark.fast


def test_finished_runs_are_listed_by_algo_and_seed_and_the_others_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make_run: Callable[..., Path]
) -> None:
    la = make_run(tmp_path, "a", "la-dppo", 1, 3, "policy.pt")
    ppo = make_run(tmp_path, "b", "ppo", 0, 3, "ppo_policies.pt")
    cut = make_run(tmp_path, "c", "dppo", 2, 2, None)  # cut off: a checkpoint, no policy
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
