"""The finished training runs of a runs folder, one line each: ``<algo>-seed<k>``, a tab, the
final policy file (``policy.pt``, or independent PPO's ``ppo_policies.pt``).

    python -m tsodso_experiments.finished_runs runs/learning-presence

For the report scripts that act on every trained policy (``reports/learning/evaluate_runs.sh``,
``reports/learning-presence/diagnostics.sh``). A run is finished as :mod:`.report` reads it
(:func:`.report.read_run`: its policy file written and every iteration in ``metrics.csv``);
the others are named on stderr. A folder with no run folders (``*/train.json``) is an error.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from .report import read_run


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tsodso_experiments.finished_runs", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("runs", type=Path, help="folder of training run folders")
    args = p.parse_args(argv)
    dirs = sorted(d.parent for d in args.runs.glob("*/train.json")) if args.runs.is_dir() else []
    if not dirs:
        print(
            f"finished_runs: {args.runs} holds no run folders (*/train.json): train them first "
            "(reports/learning/train_runs.sh) or name the runs folder they are in",
            file=sys.stderr,
        )
        return 2
    for d in dirs:
        run = read_run(d)
        if run is None:
            print(f"finished_runs: {d} has not finished; skipped", file=sys.stderr)
            continue
        print(f"{run['algo']}-seed{run['seed']}\t{run['policy']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
