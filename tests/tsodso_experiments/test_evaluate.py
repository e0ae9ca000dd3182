"""scripts/evaluate on a short December day for every kind of method, and its bad input; the
learning report's summary from run folders."""

from __future__ import annotations

import csv
import datetime as dt
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from small_scenario import OVERRIDES, SCENARIO, SET_ARGS, TRAIN_DAYS

from ev_agents.checkpoint import PolicyFileError, load_policy_set, policy_sha256
from ev_agents.host import PolicyRefusedError, load_checked_policy
from ev_agents.network import action_noise, raw_to_env_actions
from lapg_trainer.config import TrainConfig
from lapg_trainer.train import Trainer, make_env
from lapg_trainer.train import main as train_main
from tso_node.schedules import DayAheadProvider
from tsodso_core.runfolder import FolderLock
from tsodso_core.scenario import load_scenario
from tsodso_experiments import report
from tsodso_experiments.evaluate import (
    COLUMNS,
    FREQ_COLUMNS,
    NADIR_TOL_HZ,
    EvaluationError,
    main,
    parse_eval_days,
)

pytestmark = pytest.mark.fast

DAY = "2016-12-03"
SHIPPED = "policies/la-dppo-ieee33-120ev-guarded-seed1.pt"


def _train(
    out: Path, provider: DayAheadProvider, algo: str, seed: int = 1, sets: tuple[str, ...] = ()
) -> Path:
    argv = [
        "--scenario",
        str(SCENARIO),
        *SET_ARGS,
        *(a for kv in sets for a in ("--set", kv)),
        "--days",
        *(d.isoformat() for d in TRAIN_DAYS),
        "--algo",
        algo,
        "--episodes",
        "2",
        "--seed",
        str(seed),
        "--out-dir",
        str(out),
        "--no-progress",
    ]
    assert train_main(argv, provider=provider) == 0
    return next(out.iterdir())


def _evaluate(out: Path, provider: DayAheadProvider, policies: str, days: str = DAY) -> int:
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--policy", policies]
    return main([*argv, "--days", days, "--out", str(out), "--no-progress"], provider=provider)


def test_every_method_kind_on_one_day(tmp_path: Path, provider: DayAheadProvider) -> None:
    shared = _train(tmp_path / "la", provider, "la-dppo") / "policy.pt"
    ppo = _train(tmp_path / "ppo", provider, "ppo") / "ppo_policies.pt"
    methods = [
        str(shared),
        str(ppo),
        "rule:uncoordinated",
        "rule:price_following",
        "oracle",
        "admm",
    ]
    out = tmp_path / "eval"
    assert _evaluate(out, provider, ",".join(methods)) == 0
    with (out / "evaluation.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == list(COLUMNS)
    assert [r["method"] for r in rows] == methods and {r["day"] for r in rows} == {DAY}
    for r in rows:
        parts = [float(r[k]) for k in ("fr_revenue_gbp", "p_revenue_gbp", "q_revenue_gbp")]
        total, penalty = float(r["total_gbp"]), float(r["penalty_gbp"])
        assert total == pytest.approx(sum(parts) - penalty, abs=1e-9)
        assert float(r["total_without_penalty_gbp"]) == pytest.approx(total + penalty)
        assert float(r["per_ev_gbp"]) == pytest.approx(total / 8)
    by = {r["method"]: r for r in rows}
    # The model-based methods report their planning: ADMM its iterations and messages (two per
    # station group and iteration), the others none.
    admm = by["admm"]
    assert admm["plan_converged"] == "True" and int(admm["plan_iterations"]) >= 2
    assert int(admm["plan_messages"]) % (2 * int(admm["plan_iterations"])) == 0
    assert float(by["oracle"]["plan_s"]) > 0 and int(by["oracle"]["plan_iterations"]) == 0
    assert float(by["rule:uncoordinated"]["plan_s"]) == 0.0
    # Uncoordinated charging offers no FR and pays the whole penalty on the scheduled reserve.
    assert float(by["rule:uncoordinated"]["fr_revenue_gbp"]) == 0.0
    assert float(by["rule:uncoordinated"]["penalty_gbp"]) > 0.0
    # What EVs away owe on their R̃ is part of the penalty and the same whatever the method does.
    away = {float(r["penalty_away_gbp"]) for r in rows}
    assert len({round(a, 9) for a in away}) == 1
    assert all(0.0 <= float(r["penalty_away_gbp"]) <= float(r["penalty_gbp"]) + 1e-9 for r in rows)
    # Per period: the nadir after the largest infeed loss with FR as scheduled and as delivered.
    with (out / "frequency.csv").open() as fh:
        freq = list(csv.DictReader(fh))
    assert list(freq[0]) == list(FREQ_COLUMNS) and len(freq) == len(methods) * 16
    for name in methods:
        mine = [f for f in freq if f["method"] == name]
        assert [int(f["period"]) for f in mine] == list(range(16))
        low = min(float(f["nadir_delivered_hz"]) for f in mine)
        assert float(by[name]["nadir_delivered_min_hz"]) == pytest.approx(low)
        limit = float(mine[0]["nadir_limit_hz"])
        below = sum(float(f["nadir_delivered_hz"]) < limit - 1e-3 for f in mine)
        assert int(by[name]["n_periods_nadir_below_limit_delivered"]) == below
    # The TSO's schedule is secure with the scheduled EV FR; uncoordinated EVs deliver none.
    unco = [f for f in freq if f["method"] == "rule:uncoordinated"]
    assert all(float(f["ev_reserve_delivered_mw"]) == 0.0 for f in unco)
    assert all(float(f["nadir_scheduled_hz"]) >= float(f["nadir_limit_hz"]) - 1e-3 for f in unco)
    assert all(float(f["nadir_delivered_hz"]) <= float(f["nadir_scheduled_hz"]) for f in unco)
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["methods"]) == methods and summary["days"] == [DAY]
    assert (out / "cumulative_revenue.png").stat().st_size > 1000


def test_ppo_policy_set_acts_as_the_trained_learner(tmp_path: Path, provider) -> None:
    """PPO's file (one network per EV) acts as the learner that wrote it, for any subset and
    order of EVs, loads into a host as it is, and is refused for another fleet or when altered."""
    scenario = load_scenario(SCENARIO, OVERRIDES)
    env = make_env(scenario, list(TRAIN_DAYS), provider)
    cfg = TrainConfig.from_section(scenario["train"], 0).replace(algo="ppo", seed=2, min_std=0.02)
    run = tmp_path / "policies"
    run.mkdir()
    trainer = Trainer(scenario, cfg, run, TRAIN_DAYS, env, "test", progress=False)
    trainer.step()
    trainer.finish()
    path = run / "ppo_policies.pt"
    obs, _ = env.core.reset_arrays(day=TRAIN_DAYS[0])
    want = trainer.learner.act_deterministic(obs).actions
    ids = list(env.core.agent_ids)
    policy_set = load_policy_set(path, ids[::-1], env.core.obs_layout)
    assert policy_set.model.min_std == 0.02  # the std floor travels with the file
    np.testing.assert_allclose(policy_set.act(obs[::-1]), want[::-1], atol=1e-6)
    mean, std = policy_set.mean_std(obs[::-1])  # what POLICY@sample draws around
    np.testing.assert_allclose(raw_to_env_actions(mean), want[::-1], atol=1e-6)
    assert std.shape == mean.shape and np.all(std >= 0.02)
    # An EV host holding EVs 5 and 2 gets their two networks (the host's own check).
    host_policy, sha = load_checked_policy(path.name, run, [ids[5], ids[2]])
    np.testing.assert_allclose(host_policy.act(obs[[5, 2]]), want[[5, 2]], atol=1e-6)
    assert sha == policy_sha256(path)
    with pytest.raises(PolicyRefusedError, match="another fleet"):
        load_checked_policy(path.name, run, ["ev999"])
    blob = torch.load(path, weights_only=True)
    blob["state_dict"]["mean_head.bias"][0, 0] += 1.0
    torch.save(blob, run / "altered.pt")
    with pytest.raises(PolicyFileError, match="altered"):
        load_policy_set(run / "altered.pt")


def test_sampled_actions_are_reproducible_per_seed_and_not_the_mean(
    tmp_path: Path, provider
) -> None:
    """POLICY@sample acts with the policy's Gaussian: the same rows on a rerun, other rows with
    another seed or at the mean; EV k's noise is its own stream, whatever the fleet's size."""
    names = [SHIPPED, f"{SHIPPED}@sample", f"{SHIPPED}@sample:1"]
    assert _evaluate(tmp_path / "a", provider, ",".join(names)) == 0
    rows = {r["method"]: r for r in csv.DictReader((tmp_path / "a/evaluation.csv").open())}
    assert list(rows) == names
    totals = [float(rows[n]["total_gbp"]) for n in names]
    assert len(set(totals)) == 3, totals
    day = dt.date.fromisoformat(DAY).toordinal()
    eps = action_noise(0, day, range(5), 16)
    np.testing.assert_array_equal(action_noise(0, day, [4, 1], 16), eps[[4, 1]])
    assert not np.array_equal(action_noise(0, day + 1, range(5), 16), eps)
    assert abs(eps.mean()) < 0.2 and abs(eps.std() - 1.0) < 0.2
    # A rerun gives the same row; ev.action_seed (the live hosts' sampling) makes a plain file
    # sampled with that seed, named so
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--set", "ev.action_seed=1"]
    argv += ["--policy", SHIPPED, "--days", DAY, "--out", str(tmp_path / "b"), "--no-progress"]
    assert main(argv, provider=provider) == 0
    again = next(csv.DictReader((tmp_path / "b/evaluation.csv").open()))
    timing = ("decision_ms_p50", "decision_ms_p99")
    assert {k: v for k, v in again.items() if k not in timing} == {
        k: v for k, v in rows[names[2]].items() if k not in timing
    }


def test_a_noise_scale_goes_from_the_mean_to_the_trained_gaussian(tmp_path: Path, provider) -> None:
    """@sample:SEED:SCALE multiplies the std: SCALE 0 acts at the mean (the same row), SCALE 1
    is @sample:SEED, 0.5 neither; ev.action_noise_scale does the same for a row without SCALE,
    and names it with its scale."""
    scaled = [f"{SHIPPED}@sample:1:{x}" for x in ("0", "0.5", "1")]
    names = [SHIPPED, f"{SHIPPED}@sample:1", *scaled]
    assert _evaluate(tmp_path / "a", provider, ",".join(names)) == 0
    rows = {r["method"]: r for r in csv.DictReader((tmp_path / "a/evaluation.csv").open())}
    total = {n: float(rows[n]["total_gbp"]) for n in names}
    assert total[scaled[0]] == pytest.approx(total[SHIPPED], abs=1e-6)
    assert total[scaled[2]] == total[names[1]]
    assert len({round(total[n], 6) for n in (SHIPPED, scaled[1], scaled[2])}) == 3, total
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--set", "ev.action_noise_scale=0.5"]
    argv += ["--policy", f"{SHIPPED}@sample:1", "--days", DAY, "--out", str(tmp_path / "b")]
    assert main([*argv, "--no-progress"], provider=provider) == 0
    again = next(csv.DictReader((tmp_path / "b/evaluation.csv").open()))
    assert again["method"] == scaled[1]
    assert float(again["total_gbp"]) == total[scaled[1]]


@pytest.mark.parametrize(
    ("policies", "days", "why"),
    [
        ("missing.pt", DAY, "neither a baseline"),
        ("rule:fancy", DAY, "unknown rule"),
        ("rule:uncoordinated", "2016-11-30", "not a test day"),
        ("rule:uncoordinated", "2016-12-40", "not YYYY-MM-DD"),
        ("rule:uncoordinated@sample", DAY, "is not a policy file"),
        (f"{SHIPPED}@sample:x", DAY, "@sample:SEED:SCALE (SEED a non-negative integer"),
        (f"{SHIPPED}@sample:0:-1", DAY, "SCALE a number ≥ 0"),
        (f"{SHIPPED}@sample:0:1:2", DAY, "SCALE a number ≥ 0"),
        (f"{SHIPPED}@sample:0:inf", DAY, "SCALE a number ≥ 0"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(
    tmp_path: Path, provider, capsys, policies: str, days: str, why: str
) -> None:
    out = tmp_path / "eval"
    assert _evaluate(out, provider, policies, days) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0]
    assert not out.exists()


def test_an_existing_evaluation_is_not_overwritten(tmp_path: Path, provider, capsys) -> None:
    out = tmp_path / "eval"
    out.mkdir()
    (out / "evaluation.csv").write_text("kept\n")
    assert _evaluate(out, provider, "rule:uncoordinated") == 2
    assert "another --out" in capsys.readouterr().err
    assert (out / "evaluation.csv").read_text() == "kept\n"


def test_a_cut_off_evaluation_resumes_with_the_days_it_lacks(tmp_path: Path, provider) -> None:
    """--resume keeps the rows written, drops the frequency rows of an unfinished day, and
    evaluates only what is missing; the summary covers every day asked for."""
    out = tmp_path / "eval"
    assert _evaluate(out, provider, "rule:uncoordinated") == 0
    first = (out / "evaluation.csv").read_text()
    with (out / "frequency.csv").open("a") as fh:  # a day cut off after some periods
        fh.write("rule:uncoordinated,2016-12-04,0,0,0,49.5,49.5,49.2,0.1,0.5\n")
    days = f"{DAY},2016-12-04"
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--policy", "rule:uncoordinated"]
    argv += ["--days", days, "--out", str(out), "--no-progress", "--resume"]
    assert main(argv, provider=provider) == 0
    text = (out / "evaluation.csv").read_text()
    assert text.startswith(first) and text.count("\n") == 3
    with (out / "frequency.csv").open() as fh:
        freq = list(csv.DictReader(fh))
    assert len(freq) == 2 * 16 and sum(f["day"] == "2016-12-04" for f in freq) == 16
    summary = json.loads((out / "summary.json").read_text())
    assert summary["methods"]["rule:uncoordinated"]["days"] == 2


def test_an_evaluation_cut_off_before_its_first_day_resumes(tmp_path: Path, provider) -> None:
    """A run killed before its first day leaves empty CSVs (the header comes with the first
    row); --resume starts it over instead of refusing the files as of another version."""
    out = tmp_path / "eval"
    out.mkdir()
    (out / "evaluation.csv").write_text("")
    (out / "frequency.csv").write_text("")
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--policy", "rule:uncoordinated"]
    argv += ["--days", DAY, "--out", str(out), "--no-progress", "--resume"]
    assert main(argv, provider=provider) == 0
    with (out / "evaluation.csv").open() as fh:
        assert [r["day"] for r in csv.DictReader(fh)] == [DAY]


def test_a_folder_another_evaluation_writes_is_refused(tmp_path: Path, provider, capsys) -> None:
    """Two evaluations into one --out at once would both write the days it lacks: the second is
    one error, and the first's rows stay as they were; once the first is done it resumes."""
    out = tmp_path / "eval"
    assert _evaluate(out, provider, "rule:uncoordinated") == 0
    before = (out / "evaluation.csv").read_text()
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--policy", "rule:uncoordinated"]
    argv += ["--days", f"{DAY},2016-12-04", "--out", str(out), "--no-progress", "--resume"]
    with FolderLock(out):  # as the other scripts/evaluate holds it while it runs
        assert main(argv, provider=provider) == 2
        assert (out / "evaluation.csv").read_text() == before
    err = capsys.readouterr().err
    assert "another scripts/evaluate" in err and "--resume" in err and err.count("\n") == 1
    assert main(argv, provider=provider) == 0
    assert (out / "evaluation.csv").read_text().count("\n") == 3
    assert list(out.glob(".*")) == []  # no lock file left behind


def test_december_is_all_31_test_days() -> None:
    days = parse_eval_days("december")
    assert len(days) == 31 and days[0].isoformat() == "2016-12-01"


def test_training_days_only_with_split_train() -> None:
    """Choosing among policies happens on training days (--split train), never on December;
    a day of the other split is refused, naming the option that would take it."""
    november = parse_eval_days("november", "train")
    assert len(november) == 30 and {d.month for d in november} == {11}
    assert parse_eval_days("2016-03-02,2016-03-02", "train") == [dt.date(2016, 3, 2)]
    with pytest.raises(EvaluationError, match="--split train"):
        parse_eval_days("2016-11-03")
    with pytest.raises(EvaluationError, match="--split train"):
        parse_eval_days("november")
    with pytest.raises(EvaluationError, match="--split test"):
        parse_eval_days("december", "train")
    with pytest.raises(EvaluationError, match="not a training day"):
        parse_eval_days("2016-12-07", "train")


# ----------------------------------------------------------------------------- report
def _fake_run(root: Path, algo: str, seed: int, rewards: list[float], uploads: list[int]) -> Path:
    """A run folder as scripts/train leaves it (train.json, metrics.csv, a final policy file)."""
    d = root / f"{algo}-{seed}"
    d.mkdir(parents=True)
    n = len(rewards)
    info = {"command": f"scripts/train --algo {algo}", "config": {"algo": algo, "seed": seed}}
    info["config"]["iterations"] = n
    (d / "train.json").write_text(json.dumps(info))
    with (d / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["iteration", "reward_total_gbp", "uploads", "upload_bytes", "wall_s"])
        for k in range(n):
            w.writerow([k + 1, rewards[k], uploads[k], 10 * uploads[k], 0.5])
    (d / ("ppo_policies.pt" if algo == "ppo" else "policy.pt")).write_bytes(b"x")
    return d


def test_report_summary_from_run_folders(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    n = 150
    for seed, offset in ((0, 0.0), (1, 10.0)):
        r = [float(k) + offset for k in range(n)]
        _fake_run(runs, "la-dppo", seed, r, [40] * n)
        _fake_run(runs, "dppo", seed, r, [120] * n)
    unfinished = _fake_run(runs, "ppo", 0, [1.0] * 10, [120] * 10)
    (unfinished / "ppo_policies.pt").unlink()
    out = tmp_path / "report"
    assert report.main(["--runs", str(runs), "--out", str(out)]) == 0
    doc = json.loads((out / "summary.json").read_text())
    la = doc["algorithms"]["la-dppo"]
    assert la["iterations"] == n and la["seeds"] == [0, 1]
    assert la["uploads"] == 40 * n and doc["algorithms"]["dppo"]["uploads"] == 120 * n
    # Mean of the last 100 iterations (49..148 and 59..158), then over the seeds.
    assert la["final_reward_gbp"] == pytest.approx((99.5 + 109.5) / 2)
    assert "ppo" not in doc["algorithms"] and doc["not_finished"] == [str(unfinished)]
    for png in ("reward_curves.png", "communication_rounds.png"):
        assert (out / png).stat().st_size > 1000


def test_running_mean() -> None:
    np.testing.assert_allclose(report.running_mean(np.arange(5.0), 2), [0, 0.5, 1.5, 2.5, 3.5])


def test_report_keeps_each_runs_small_files(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    _fake_run(runs, "dppo", 3, [1.0, 2.0], [120, 120])
    out = tmp_path / "report"
    assert report.main(["--runs", str(runs), "--out", str(out)]) == 0
    kept = out / "training" / "dppo-seed3"
    assert (kept / "metrics.csv").read_text() == (runs / "dppo-3" / "metrics.csv").read_text()
    assert sorted(p.name for p in kept.iterdir()) == ["metrics.csv", "train.json"]


# ----------------------------------------------------------------------------- compare
def _eval_folder(
    folder: Path,
    method: str,
    totals: list[float],
    away: list[float] | None = None,
    extra: dict | None = None,
) -> None:
    """An evaluation.csv as scripts/evaluate writes it, with the given daily totals (and
    penalties of EVs away; None: a csv from before that column), ``extra`` in every row."""
    folder.mkdir(parents=True)
    cols = [c for c in COLUMNS if away is not None or c != "penalty_away_gbp"]
    with (folder / "evaluation.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, cols)
        w.writeheader()
        for k, total in enumerate(totals):
            row = dict.fromkeys(cols, 0.0)
            if away is not None:
                row.update(penalty_gbp=away[k], penalty_away_gbp=away[k])
            row.update(method=method, day=f"2016-12-{k + 1:02d}", total_gbp=total)
            row.update(user_satisfaction=1.0, plan_converged=True, **(extra or {}))
            w.writerow(row)


def test_compare_averages_seeds_and_keeps_the_common_days(tmp_path: Path) -> None:
    from tsodso_experiments import compare

    learning = tmp_path / "learning"
    _eval_folder(learning / "la-dppo-seed0", "a.pt", [10.0, 20.0, 30.0])
    _eval_folder(learning / "la-dppo-seed1", "b.pt", [14.0, 24.0, 34.0])
    plan = {"plan_iterations": 7, "plan_messages": 28, "plan_primal_residual_kw": 0.5}
    _eval_folder(tmp_path / "admm", "admm", [5.0, 5.0], extra=plan)  # two days so far
    out = tmp_path / "cmp"
    argv = ["--learning", str(learning), "--evaluations", str(tmp_path / "admm")]
    assert compare.main([*argv, "--out", str(out)]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["days"] == ["2016-12-01", "2016-12-02"]
    la = doc["methods"]["la-dppo"]
    assert la["cumulative_total_gbp"] == pytest.approx((30 + 38) / 2)
    assert la["cumulative_total_gbp_per_seed"] == {"0": 30.0, "1": 38.0}
    assert doc["ratios"]["la-dppo_over_admm"] == pytest.approx(34.0 / 10.0)
    assert (out / "cumulative_revenue.png").stat().st_size > 1000
    # table.md: a row per method with the summary's figures, then the ratios beside the paper's
    table = (out / "table.md").read_text().splitlines()
    assert table[0].startswith("2 days (2016-12-01 … 2016-12-02)")
    la_row = next(line for line in table if line.startswith("| la-dppo (2 seeds, mean) |"))
    assert la_row.split(" | ")[1] == "34.0"
    assert "| admm | 10.0 |" in "\n".join(table)
    assert "| la-dppo / admm | 3.400 | – | 1.246 |" in table
    # the planners' table: ADMM's iterations, messages and residuals (the learned have none)
    assert "| admm | 2 | 7.0 | 28.0 | 0.5 | 0 |" in "\n".join(table)
    assert not any(line.startswith("| la-dppo |") for line in table)
    assert compare.main(["--evaluations", str(tmp_path / "none"), "--out", str(out)]) == 2
    # A second learning folder under a label: its methods stand beside the first's.
    _eval_folder(tmp_path / "multi" / "ppo-seed0", "c.pt", [1.0, 2.0])
    argv += ["--learning", f"e4m4-={tmp_path / 'multi'}"]
    assert compare.main([*argv, "--out", str(out)]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["methods"]["e4m4-ppo"]["cumulative_total_gbp"] == pytest.approx(3.0)
    assert doc["methods"]["la-dppo"]["cumulative_total_gbp"] == pytest.approx((30 + 38) / 2)
    assert compare.main([*argv, "--learning", str(tmp_path / "gone"), "--out", str(out)]) == 2


def test_compare_charges_older_rows_the_penalty_of_evs_away(tmp_path: Path) -> None:
    from tsodso_experiments import compare

    learning = tmp_path / "learning"
    _eval_folder(learning / "la-dppo-seed0", "a.pt", [10.0, 20.0])  # before the column
    _eval_folder(tmp_path / "ref", "oracle", [9.0, 15.0], away=[2.0, 3.0])
    out = tmp_path / "cmp"
    argv = ["--learning", str(learning), "--evaluations", str(tmp_path / "ref"), "--out", str(out)]
    assert compare.main([*argv, "--away-from", str(tmp_path / "ref")]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["rows_charged_away_penalty"] == 2
    la, oracle = doc["methods"]["la-dppo"], doc["methods"]["oracle"]
    assert la["cumulative_total_gbp"] == pytest.approx(30.0 - 5.0)
    assert la["cumulative_penalty_gbp"] == la["cumulative_penalty_away_gbp"] == pytest.approx(5.0)
    assert oracle["cumulative_total_gbp"] == pytest.approx(24.0)  # it had the column: unchanged
    assert doc["ratios"]["la-dppo_over_oracle"] == pytest.approx(25.0 / 24.0)
    assert doc["ratios_without_penalty_away"]["la-dppo_over_oracle"] == pytest.approx(30.0 / 29.0)
    # Without --away-from the older rows stay as they were and say they lack the column.
    assert compare.main(argv) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["methods"]["la-dppo"]["cumulative_penalty_away_gbp"] is None
    assert doc["ratios_without_penalty_away"] == {}
    # A folder whose methods disagree on it (firm FR beside priced) is refused.
    _eval_folder(tmp_path / "mixed", "oracle", [1.0, 1.0], away=[2.0, 9.0])
    with (tmp_path / "mixed" / "evaluation.csv").open("a", newline="") as fh:
        row = dict.fromkeys(COLUMNS, 0.0)
        row.update(method="x", day="2016-12-02", penalty_away_gbp=1.0, plan_converged=True)
        csv.DictWriter(fh, COLUMNS).writerow(row)
    assert compare.main([*argv, "--away-from", str(tmp_path / "mixed")]) == 2


def test_frequency_table_sums_each_delivery_over_the_common_days(tmp_path: Path) -> None:
    from tsodso_experiments import frequency

    def folder(name: str, below: list[int], delivered_mw: float, days: int) -> Path:
        path = tmp_path / name
        _eval_folder(path, "oracle", [1.0] * days, away=[0.0] * days)
        rows = list(csv.DictReader((path / "evaluation.csv").open()))
        for k, r in enumerate(rows):
            r.update(
                n_periods_nadir_below_limit_delivered=below[k], nadir_delivered_min_hz=49.1 + k
            )
            r.update(nadir_scheduled_min_hz=49.2)
        with (path / "evaluation.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        with (path / "frequency.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, FREQ_COLUMNS)
            w.writeheader()
            for r in rows:
                for period in range(4):
                    f = dict.fromkeys(FREQ_COLUMNS, 0.0)
                    f.update(method="oracle", day=r["day"], period=period)
                    f.update(ev_reserve_scheduled_mw=10.0, ev_reserve_delivered_mw=delivered_mw)
                    # 3 mHz lower per MW short
                    f.update(nadir_limit_hz=49.2, nadir_scheduled_hz=49.2)
                    f.update(nadir_delivered_hz=49.2 - 0.003 * (10.0 - delivered_mw))
                    w.writerow(f)
        return path

    priced = folder("priced", [3, 1, 2], 8.0, 3)
    firm = folder("firm", [0, 1], 10.0, 2)  # still running: two days
    out = tmp_path / "freq"
    argv = ["--folder", f"priced={priced}", "--folder", f"firm, pooled={firm}"]
    assert frequency.main([*argv, "--methods", "oracle", "--out", str(out)]) == 0
    doc = json.loads((out / "frequency_summary.json").read_text())
    assert doc["days"] == ["2016-12-01", "2016-12-02"] and doc["periods_per_day"] == 4
    p, f = doc["rows"]
    assert (p["fr_delivery"], p["n_periods_nadir_below_limit_delivered"]) == ("priced", 4)
    assert p["ev_reserve_delivered_mw_periods"] == pytest.approx(64.0)
    assert f["n_periods_nadir_below_limit_delivered"] == 1
    assert f["nadir_delivered_min_hz"] == pytest.approx(49.1)
    assert p["shortfall_mw_median_below"] == pytest.approx(2.0)
    assert p["shortfall_share_p90_below"] == pytest.approx(0.2)
    assert p["nadir_hz_lost_per_mw_short"] == pytest.approx(0.003)
    assert f["shortfall_mw_median_below"] is None and f["n_periods_with_shortfall"] == 0
    assert frequency.NADIR_TOL_HZ == NADIR_TOL_HZ  # the evaluation's tolerance
    table = (out / "frequency.md").read_text()
    assert "| priced | oracle | 4 | 49.100 | 49.200 | 64 / 80 (80.0 %) | 2.00, 2.00 |" in table
    assert "of 8)" in table and "'firm, pooled=" in table  # the command quoted as given
    # a method a folder lacks, or a folder without a label, is one clear error
    assert frequency.main([*argv, "--methods", "admm", "--out", str(out)]) == 2
    assert frequency.main(["--folder", str(priced), "--methods", "oracle", "--out", str(out)]) == 2


def test_day_figures_per_station_group(tmp_path: Path, provider, monkeypatch) -> None:
    """One day of one method: a row per tick and station group, the groups' P summing to the
    fleet's, and the two figures."""
    from tsodso_experiments import day_figures

    monkeypatch.setattr(day_figures, "TsoDsoEvEnv", _env_with(provider))
    out = tmp_path / "day"
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--policy", "rule:price_following"]
    assert day_figures.main([*argv, "--day", DAY, "--out", str(out)]) == 0
    with (out / "day.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    stations = {r["station"] for r in rows}
    assert len(rows) == 16 * len(stations) and list(rows[0]) == list(day_figures.DAY_COLUMNS)
    assert all(0.9 < float(r["voltage_pu"]) < 1.1 for r in rows)
    for name in ("ev_schedule.png", "f_v_profile.png"):
        assert (out / name).stat().st_size > 1000
    assert day_figures.main([*argv, "--day", "2016-11-30", "--out", str(out)]) == 2


def _env_with(provider):
    """TsoDsoEvEnv with the tests' day-ahead provider (the CLI builds its own)."""
    from tsodso_env.env import TsoDsoEvEnv

    def make(*args, **kwargs):
        return TsoDsoEvEnv(*args, provider=provider, **kwargs)

    return make


def test_policies_of_other_observations_evaluate_side_by_side(
    tmp_path: Path, provider: DayAheadProvider
) -> None:
    """A policy trained with ev.observation: window keeps its layout in its file; evaluated
    beside one of the base layout and a rule, each observes what it was trained on; and the
    diagnostics of it run against the oracle."""
    from ev_agents.checkpoint import load_any_policy
    from ev_agents.observation import OBSERVATIONS
    from tsodso_experiments import diagnostics

    base = _train(tmp_path / "base", provider, "la-dppo") / "policy.pt"
    window = _train(tmp_path / "win", provider, "la-dppo", sets=("ev.observation=window",))
    window = window / "policy.pt"
    assert load_any_policy(window).obs_layout == OBSERVATIONS["window"]
    assert load_any_policy(base).obs_layout == OBSERVATIONS["base"]
    out = tmp_path / "eval"
    assert _evaluate(out, provider, f"{window},{base},rule:price_following") == 0
    with (out / "evaluation.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["method"] for r in rows] == [str(window), str(base), "rule:price_following"]
    diag = tmp_path / "diag"
    argv = ["--scenario", str(SCENARIO), *SET_ARGS, "--policy", str(window)]
    argv += ["--days", DAY, "--day", DAY, "--out", str(diag)]
    assert diagnostics.main(argv, provider=provider) == 0
    doc = json.loads((diag / "diagnostics.json").read_text())
    assert doc["observation"] == list(OBSERVATIONS["window"])
    for name, part in doc["by_station_type"].items():
        if name in ("home", "office"):
            assert 0.0 <= part["fr_held_over_scheduled_plugged_in"] <= 1.0 + 1e-9
    assert doc["by_station_type"]["departures_oracle"]["n"] >= 0
    with (diag / "actions.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert {r["station_type"] for r in table} <= {"home", "office"} and len(table) % 24 == 0
    assert (diag / "diagnostics.png").stat().st_size > 10_000
    assert diagnostics.main([*argv[:-2], "--out", str(diag), "--day", "2016-05-01"]) == 2
