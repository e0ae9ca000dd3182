"""Launch a tsodso scenario: validate it, create the run folder, start every node, supervise.

Each node runs as its own process with a generated parameters file and ``use_sim_time``; their
log lines are prefixed with the node's name. Ctrl-C/SIGTERM shuts every node down (SIGINT, then
SIGTERM, then SIGKILL). A required node that fails stops the run with a non-zero exit naming it.
The last line printed is the run folder's path.

No log line is a protocol: a monitor node inside this process (``tsodso_bringup.node``) watches
the graph; the DSO starts once the TSO's final schedule is latched on ``/tso/day_ahead``, and
the progress bar follows the ticks settled on ``/dso/grid_state`` (the iterations on
``/lapg/policy`` in train mode). Without ``--verbose`` the nodes' per-tick progress loggers are
set to WARN (the bar shows that progress).

The package's entry point (``ros2 run tsodso_bringup launch``); ``scripts/launch.py`` and
``scripts/run`` call :func:`main`.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import sys
from pathlib import Path

# The repository (TSODSO_ROOT, set by scripts/env.sh; else this source tree's root): the default
# scenario and a scenario's relative run.out_dir are read from there.
REPO = Path(os.environ.get("TSODSO_ROOT") or Path(__file__).resolve().parents[4])
DEFAULT_SCENARIO = REPO / "config" / "scenarios" / "default.yaml"


def _import_path() -> None:
    """Without a sourced workspace, still find the pure packages (for --help and --dry-run)."""
    for pkg in sorted((REPO / "ros_ws" / "src").iterdir()):
        if (pkg / "setup.py").exists() and str(pkg) not in sys.path:
            sys.path.append(str(pkg))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="launch.py",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
        "  scripts/launch.py                                  # the default scenario\n"
        "  scripts/launch.py config/scenarios/ieee69_test_day.yaml --ticks 8\n"
        "  scripts/launch.py --set day=2016-12-20 --set dso.feeder=ieee69 --dry-run\n"
        "  scripts/launch.py --pacing realtime --rtf 300       # paced, for a live demo\n"
        "  scripts/launch.py --set run.external_hosts=[ev_host_office]   # office runs elsewhere\n"
        "  scripts/launch.py --host ev_host_office   # ... and on that machine: the host alone",
    )
    parser.add_argument(
        "scenario",
        nargs="?",
        default=str(DEFAULT_SCENARIO),
        help="scenario YAML (default: config/scenarios/default.yaml)",
    )
    parser.add_argument(
        "--mode",
        choices=("run", "train"),
        default="run",
        help="run: one day (default); train: LA-DPPO/DPPO through the live graph "
        "(TSO, DSO, learning EV hosts and the lapg_trainer node)",
    )
    parser.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="train mode: continue this run folder (its config.yaml; the trainer resumes from "
        "its trainer_checkpoint.pt)",
    )
    parser.add_argument(
        "--iterations", type=int, help="train mode: iterations (= --set train.iterations=N)"
    )
    parser.add_argument(
        "--algo", choices=("la-dppo", "dppo"), help="train mode: = --set train.algo=..."
    )
    parser.add_argument(
        "--host",
        metavar="NAME",
        help="start only this EV host of the scenario (on another machine of the DDS domain; "
        "the DSO side lists it in run.external_hosts), with the same scenario and --set",
    )
    parser.add_argument(
        "--run-dir",
        metavar="DIR",
        help="with --host: write ev.csv and the host's state into DIR (e.g. a folder shared "
        "with the DSO side) instead of a new run folder",
    )
    parser.add_argument(
        "--no-record",
        action="store_true",
        help="do not record the graph into the run folder's graph.mcap (run mode records "
        "every topic by default; train mode never does: docs/recording.md)",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="validate, print the commands and parameter files, start nothing",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set n_ticks=8 (repeatable)",
    )
    parser.add_argument(
        "--ticks", type=int, help="simulate only the first N ticks (= --set n_ticks=N)"
    )
    parser.add_argument("--pacing", choices=("fast", "realtime"), help="= --set run.pacing=...")
    parser.add_argument(
        "--rtf", type=float, help="real-time factor (= --set run.real_time_factor=...)"
    )
    parser.add_argument(
        "--out-dir", help="folder for run folders (default: the scenario's run.out_dir)"
    )
    parser.add_argument("--name", help="run name prefix (default: the scenario's name)")
    parser.add_argument(
        "--verbose",
        action="store_true",
        help="print every node log line, including per-tick progress",
    )
    parser.add_argument(
        "--grace-s",
        type=float,
        default=5.0,
        help="seconds between SIGINT and SIGTERM at shutdown (default 5)",
    )
    return parser.parse_args(argv)


def overrides_from(args: argparse.Namespace) -> dict:
    from tsodso_core.scenario import parse_override

    out = dict(parse_override(text) for text in args.set)
    for key, value in (
        ("n_ticks", args.ticks),
        ("run.pacing", args.pacing),
        ("run.real_time_factor", args.rtf),
        ("name", args.name),
        ("run.out_dir", args.out_dir),
        ("train.iterations", getattr(args, "iterations", None)),
        ("train.algo", getattr(args, "algo", None)),
    ):
        if value is not None:
            out[key] = value
    return out


def finalize(run_dir: Path, scenario: dict) -> None:
    """Post-run report from the run folder: EV revenues, satisfaction, frequency, figures."""
    if scenario["ev"]["n_ev"] > 0 and (run_dir / "ev.csv").exists():
        from tsodso_bringup.report import finalize_run

        finalize_run(run_dir, float(scenario["ev"]["fleet"].get("cohort_size", 1.0)))


def print_summary(run_dir: Path) -> None:
    path = run_dir / "summary.json"
    if not path.exists():
        print(f"(no summary.json in {run_dir})")
        return
    summary = json.loads(path.read_text())
    for line in summary.get("text", []):
        print(line)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    _import_path()
    from tsodso_bringup.plan import PlanError, check_plan, plan_nodes
    from tsodso_bringup.progress import progress_log_levels
    from tsodso_bringup.supervisor import Supervisor
    from tsodso_core.discovery import discovery_env
    from tsodso_core.runfolder import new_run_dir
    from tsodso_core.scenario import ScenarioError, dump_scenario, load_scenario

    if args.run_dir and not args.host:
        print("launch.py: error: --run-dir goes with --host NAME", file=sys.stderr)
        return 2
    resume = Path(args.resume) if args.resume else None
    if resume is not None and (args.mode != "train" or not (resume / "config.yaml").is_file()):
        print(
            f"launch.py: error: --resume {resume}: give the folder of a --mode train run "
            "(it holds config.yaml), with --mode train",
            file=sys.stderr,
        )
        return 2
    try:
        source = resume / "config.yaml" if resume is not None else args.scenario
        scenario = load_scenario(source, overrides_from(args))
        check_plan(scenario, args.mode)  # e.g. the hosts' starting policy, before any start
    except (ScenarioError, PlanError) as exc:
        print(f"launch.py: error: {exc}", file=sys.stderr)
        return 2
    out_dir = Path(scenario["run"]["out_dir"])
    if not out_dir.is_absolute():
        out_dir = REPO / out_dir
    if args.dry_run:
        run_dir = out_dir / f"{scenario['name']}-<timestamp>"
        params_dir = Path(os.environ.get("TMPDIR", "/tmp")) / "tsodso-dry-run"
    elif args.run_dir:
        run_dir = Path(args.run_dir).resolve()
        run_dir.mkdir(parents=True, exist_ok=True)
        params_dir = run_dir / "params"
    else:
        name = f"{scenario['name']}-{args.host}" if args.host else scenario["name"]
        run_dir = resume.resolve() if resume is not None else new_run_dir(out_dir, name)
        params_dir = run_dir / "params"
    config_path = run_dir / "config.yaml"
    try:
        keystore = keystore_of(scenario, run_dir, args.host)
        specs = plan_nodes(
            scenario,
            run_dir,
            config_path,
            args.mode,
            only_host=args.host,
            record=not args.no_record,
            keystore=keystore,
        )
        if keystore and not args.dry_run:
            provision_keys(keystore, scenario, specs)
    except PlanError as exc:
        print(f"launch.py: error: {exc}", file=sys.stderr)
        return 2
    for spec in specs:
        spec.log_levels.update(progress_log_levels(spec.name, args.verbose))
    env, notes = discovery_env(scenario["run"]["discovery"], os.environ)
    supervisor = Supervisor(
        specs, params_dir, env={**os.environ, **env}, grace_sigint_s=args.grace_s
    )
    if args.dry_run:
        for note in notes:
            print(f"# discovery: {note}")
        for spec, cmd, params in supervisor.commands():
            print(f"# {spec.name} (required={spec.required}, ends_run={spec.ends_run})")
            print(shlex.join(cmd))
            print(params.read_text())
        return 0
    text = dump_scenario(scenario)
    if args.host and config_path.is_file() and config_path.read_text() != text:
        print(
            f"launch.py: error: {config_path} holds another resolved scenario: give --host the "
            "scenario and --set overrides the DSO side was started with",
            file=sys.stderr,
        )
        return 2
    config_path.write_text(text)
    for note in notes:
        print(f"launch.py: discovery: {note}", flush=True)
    os.environ.update(env)  # the launcher's monitor node discovers as its nodes do
    return supervise(supervisor, run_dir, scenario, args.verbose, args.mode, args.host)


def keystore_of(scenario: dict, run_dir: Path, host: str | None) -> str:
    """run.security signed: the keystore the nodes sign with ('' when off). A run on one
    machine without run.keystore gets one in its run folder; a --host run must be given the
    keystore holding that host's key."""
    from tsodso_bringup.plan import PlanError

    run = scenario["run"]
    if run["security"] != "signed":
        return ""
    if run["keystore"]:
        return str(run["keystore"])
    if host:
        raise PlanError(
            f"key 'run.keystore': run.security is signed and --host {host} runs on its own "
            "machine: give the keystore holding its private key (`scripts/keys init K` on one "
            "machine, then copy K/public/ and K/private/<host>.pem here), or set "
            "run.security=off"
        )
    return str(run_dir / "keys")


def provision_keys(keystore: str, scenario: dict, specs: list) -> None:
    """Make the keys of a run-folder keystore; check a given one holds this machine's keys."""
    from tsodso_bringup.plan import PlanError, signing_parties
    from tsodso_core.signing import KeyStoreError, Signer, init_keystore, public_keys

    parties = [
        p for p in signing_parties(specs) if p != "operator" or not scenario["run"]["keystore"]
    ]
    try:
        if not scenario["run"]["keystore"]:
            init_keystore(Path(keystore), parties)
        public_keys(Path(keystore))
        for party in parties:
            Signer.from_keystore(Path(keystore), party)
    except KeyStoreError as exc:
        raise PlanError(f"key 'run.keystore': {exc}") from None


def supervise(
    supervisor,
    run_dir: Path,
    scenario: dict,
    verbose: bool,
    mode: str = "run",
    host: str | None = None,
) -> int:
    from tqdm import tqdm

    try:
        from tsodso_bringup.node import MonitorThread
        from tsodso_bringup.plan import RECORDER_NODE
        from tsodso_bringup.progress import RECORDER_SUBSCRIBED, SCHEDULE_LATCHED
        from tsodso_bringup.recorder import RUN_TOPICS
    except ImportError as exc:
        print(
            f"launch.py: error: the launcher's monitor node needs the built workspace ({exc}): "
            "source scripts/env.sh first, or use scripts/run",
            file=sys.stderr,
        )
        return 2
    train = mode == "train"
    bar = tqdm(
        total=scenario["train"]["iterations"] if train else scenario["n_ticks"],
        unit="iteration" if train else "tick",
        desc=scenario["name"],
        file=sys.stderr,
        dynamic_ncols=True,
        disable=None,
    )

    def on_line(name: str, line: str) -> None:
        tqdm.write(f"[{name}] {line}", file=sys.stdout)

    def on_progress(n: int) -> None:
        bar.n = n
        bar.refresh()

    def on_schedule(day: str) -> None:
        tqdm.write(
            f"launch.py: the TSO's final schedule for {day} is latched on /tso/day_ahead: "
            "starting the nodes that wait for it",
            file=sys.stdout,
        )
        supervisor.notify(SCHEDULE_LATCHED)

    def on_recorder() -> None:
        tqdm.write(
            "launch.py: the recorder reads every run topic: starting the nodes that wait for it",
            file=sys.stdout,
        )
        supervisor.notify(RECORDER_SUBSCRIBED)

    gated = any(spec.start_after == SCHEDULE_LATCHED for spec in supervisor.specs)
    recorded = any(spec.start_after == RECORDER_SUBSCRIBED for spec in supervisor.specs)
    supervisor.on_line = on_line
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _f: supervisor.request_stop(signal.Signals(signum).name))
    monitor = MonitorThread(
        scenario_day_iso=scenario["day"].isoformat(),
        n_ticks=int(scenario["n_ticks"]),
        train=train,
        on_schedule=on_schedule if gated else None,
        on_progress=on_progress,
        recorder=(RECORDER_NODE, list(RUN_TOPICS)) if recorded else None,
        on_recorder=on_recorder if recorded else None,
    )
    try:
        outcome = supervisor.run()
    finally:
        monitor.stop()
    bar.close()
    if outcome.failed_node:
        print(f"launch.py: error: {outcome.message}; its last log lines:", file=sys.stderr)
        for line in outcome.last_lines:
            print(f"  [{outcome.failed_node}] {line}", file=sys.stderr)
    elif outcome.exit_code != 0:
        print(f"launch.py: {outcome.message}; every node was shut down", file=sys.stderr)
    if not outcome.failed_node and not train and host is None:  # the DSO side reports
        finalize(run_dir, scenario)
        print_summary(run_dir)
    print(run_dir)
    return outcome.exit_code


if __name__ == "__main__":
    sys.exit(main())
