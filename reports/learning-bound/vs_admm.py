"""LA-DPPO and DPPO with the bound term against admm on the December days admm has.

    python3 reports/learning-bound/vs_admm.py

Sums each method's ``total_gbp`` over the days of ``../evaluation-declared/admm/evaluation.csv``
(computed with the 30-s TSO stop) in this folder's ``december/*/evaluation.csv``; the learned
rows are the mean over the three seeds. Prints one JSON line.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent


def totals(path: Path, days: set[str]) -> dict[str, float]:
    out: dict[str, float] = defaultdict(float)
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            if r["day"] in days:
                out[r["method"].split("/")[-1]] += float(r["total_gbp"])
    return dict(out)


def main() -> None:
    admm_csv = HERE.parent / "evaluation-declared" / "admm" / "evaluation.csv"
    with admm_csv.open(newline="") as fh:
        days = {r["day"] for r in csv.DictReader(fh)}
    admm = totals(admm_csv, days)["admm"]
    la = totals(HERE / "december" / "la-dppo" / "evaluation.csv", days)
    dp = totals(HERE / "december" / "dppo" / "evaluation.csv", days)
    ref = totals(HERE / "december" / "reference" / "evaluation.csv", days)
    la_mean, dp_mean = sum(la.values()) / len(la), sum(dp.values()) / len(dp)
    print(
        json.dumps(
            {
                "days": len(days),
                "first_day": min(days),
                "last_day": max(days),
                "admm_gbp": round(admm, 1),
                "la_dppo_mean_gbp": round(la_mean, 1),
                "dppo_mean_gbp": round(dp_mean, 1),
                "oracle_gbp": round(ref["oracle"], 1),
                "la_dppo_over_admm": round(la_mean / admm, 3),
                "dppo_over_admm": round(dp_mean / admm, 3),
                "admm_over_oracle": round(admm / ref["oracle"], 3),
            }
        )
    )


if __name__ == "__main__":
    main()
