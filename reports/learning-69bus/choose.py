"""November's choice of noise.sh and grid.sh: the method with the highest November total over
500 and 700 EVs, from OUT/november-<n>ev/summary.json, written to OUT/november.json.

    python3 reports/learning-69bus/choose.py OUT          # choose, write november.json
    python3 reports/learning-69bus/choose.py OUT --show   # print the choice written there
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SIZES = (500, 700)


def main(out: Path) -> str:
    rows: dict[str, dict[str, float]] = {}
    for n in SIZES:
        summary = json.loads((out / f"november-{n}ev" / "summary.json").read_text())
        for m, v in summary["methods"].items():
            rows.setdefault(m, {})[f"{n}ev"] = v["cumulative_total_gbp"]
    for m in rows:
        rows[m]["both"] = sum(rows[m].values())
    best = max(rows, key=lambda m: rows[m]["both"])
    doc = {
        "rule": "highest November total over 500 and 700 EVs",
        "choice": best,
        "november_total_gbp": rows,
    }
    (out / "november.json").write_text(json.dumps(doc, indent=2))
    return best


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3) or sys.argv[2:] not in ([], ["--show"]):
        sys.exit("usage: python3 reports/learning-69bus/choose.py OUT [--show]")
    if sys.argv[2:]:
        print(json.loads((Path(sys.argv[1]) / "november.json").read_text())["choice"])
    else:
        print(f"November's choice: {main(Path(sys.argv[1]))}", file=sys.stderr)
