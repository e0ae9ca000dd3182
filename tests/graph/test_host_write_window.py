"""A host killed between saving its state and appending the tick's ev.csv rows.

The EV host node saves its state, which carries the tick's rows, before it appends them to
ev.csv (``EvHostNode._write``). Here the append of tick 1 fails as a kill would leave it; the
restarted host appends exactly those rows, and a second restart appends nothing: every tick is
in ev.csv once. Real nodes in one process (no other process on the graph is needed).
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.fast]

SCENARIO = Path(__file__).resolve().parents[2] / "config/scenarios/ieee33_test_day.yaml"


def _ticks(run_dir: Path) -> Counter:
    with (run_dir / "ev.csv").open(newline="") as f:
        return Counter((r["tick"], r["ev_id"]) for r in csv.DictReader(f))


def test_rows_saved_with_the_state_are_appended_once_after_a_kill(ros_domain, tmp_path) -> None:
    import rclpy

    from ev_agents.node import EvHostNode
    from tsodso_core.signing import init_keystore

    init_keystore(tmp_path / "keys", ["ev_host"])  # run.security: signed (the default)
    args = ["--ros-args", "-p", f"scenario:={SCENARIO}", "-p", f"run_dir:={tmp_path}"]
    args += ["-p", "stations:=office", "-p", f"keystore:={tmp_path / 'keys'}"]
    rclpy.init(args=args)
    try:
        first = EvHostNode()
        n_ev = len(first.host.ev_ids)
        for tick in (0, 1):
            d, rw, energy = first.host.settle_idle()
            if tick == 1:  # killed after the state was saved, before the rows were appended

                def killed(rows):
                    raise SystemExit("killed")

                first.ev_csv.write_rows = killed
                with pytest.raises(SystemExit):
                    first._write(tick, d, rw, energy, settled=False, prices_known=False)
            else:
                first._write(tick, d, rw, energy, settled=False, prices_known=False)
        first.destroy_node()
        counts = _ticks(tmp_path)
        assert {t for t, _ in counts} == {"0"} and len(counts) == n_ev
        restarted = EvHostNode()
        assert restarted.host.tick == 2
        restarted.destroy_node()
        again = EvHostNode()
        again.destroy_node()
        counts = _ticks(tmp_path)
        assert sorted({t for t, _ in counts}) == ["0", "1"] and set(counts.values()) == {1}
        assert len(counts) == 2 * n_ev
    finally:
        rclpy.try_shutdown()
