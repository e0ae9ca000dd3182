"""Runs of the graph split over network namespaces, as on edge machines (tests and benchmarks).

The DSO side (``scripts/launch.py`` with every EV host in ``run.external_hosts``) runs in the
topology's core namespace; each EV host runs alone (``scripts/launch.py --host NAME``) in its
own namespace with a run folder of its own, as on another machine. Readers of the DSO's log
give each tick's wall time and the ticks a host missed. Each machine gets a keystore of its own
(run.security: signed, the default): every party's public key and only its own private keys.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[2]
LAUNCH = REPO / "scripts" / "launch.py"
SCENARIO = REPO / "config" / "scenarios" / "ieee33_test_day.yaml"
HOSTS = ("ev_host_office", "ev_host_home")  # the scenario's station groups, in plan order
DISCOVERY_VARS = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")
# A short day without the TSO (constant substation price), 8 EVs on the two stations.
SHORT_DAY = (
    "--set",
    "ev.n_ev=8",
    "--set",
    "tso.enabled=false",
    "--set",
    "dso.substation_price.source=constant",
    "--set",
    "ev.policy=rule:price_following",
)
# "[dso_node] [INFO] [1797435650.42] [dso_node.progress]: tick 3/8 solved in 2.1 ms ..."
# (the DSO's progress logger: printed with --verbose)
TICK_LINE = re.compile(
    r"\[dso_node\] \[\w+\] \[(\d+\.\d+)\] \[dso_node\.progress\]: tick (\d+)/\d+ solved"
)
MISSING_LINE = re.compile(r"\[dso_node\].*tick (\d+): no dispatch from host '([^']+)'")


class Proc:
    """One launcher (or script) as a subprocess in its own session, output collected."""

    def __init__(self, argv: Sequence[str], env: Mapping[str, str], log: Path) -> None:
        self.log = log
        self._file = log.open("w")
        self.proc = subprocess.Popen(
            list(argv),
            stdout=self._file,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=REPO,
            env=dict(env),
            start_new_session=True,
        )

    @property
    def output(self) -> str:
        if not self._file.closed:
            self._file.flush()
        return self.log.read_text(errors="replace")

    def wait(self, timeout_s: float) -> int | None:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, grace_s: float = 30.0) -> None:
        """SIGINT (the launcher stops its nodes), SIGKILL of the group after ``grace_s``."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGINT)
            if self.wait(grace_s) is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._file.close()

    def last_line(self) -> str:
        lines = [ln for ln in self.output.strip().splitlines() if ln.strip()]
        return lines[-1] if lines else ""


def launch_argv(*args: str, out_dir: Path, scenario: Path = SCENARIO) -> list[str]:
    return [sys.executable, "-u", str(LAUNCH), str(scenario), *args, "--out-dir", str(out_dir)]


def env_for(discovery: Mapping[str, str] | None) -> dict[str, str]:
    """This process's environment with the discovery variables replaced (None: removed, so
    the scenario's run.discovery decides)."""
    env = {k: v for k, v in os.environ.items() if k not in DISCOVERY_VARS}
    env.update(discovery or {})
    return env


def machine_keystores(folder: Path, machines: Mapping[str, Sequence[str]]) -> dict[str, Path]:
    """One keystore per machine (``scripts/keys init`` once, then split as an operator would):
    ``folder/<machine>`` holds ``public/`` of all and ``private/`` of that machine's parties."""
    from tsodso_core.signing import OPERATOR, init_keystore

    master = folder / "master"
    init_keystore(master, [p for parties in machines.values() for p in parties] + [OPERATOR])
    out = {}
    for machine, parties in machines.items():
        ks = folder / machine
        shutil.copytree(master / "public", ks / "public", dirs_exist_ok=True)
        (ks / "private").mkdir(parents=True, exist_ok=True, mode=0o700)
        for party in parties:
            shutil.copy2(master / "private" / f"{party}.pem", ks / "private" / f"{party}.pem")
        out[machine] = ks
    return out


class EdgeRun:
    """The DSO side in ``topo.core``, host ``i`` of :data:`HOSTS` in ``topo.host(i)``."""

    def __init__(
        self,
        topo,
        args: Sequence[str],
        folder: Path,
        discovery: Mapping[str, str] | None,
        core_args: Sequence[str] = (),
        host_args: Sequence[str] = (),
        scenario: Path = SCENARIO,
        start_hosts: bool = True,
    ) -> None:
        """``start_hosts=False``: only the DSO side now, the hosts at :meth:`start_hosts`."""
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        env = env_for(discovery)
        external = "run.external_hosts=[" + ",".join(HOSTS) + "]"
        machines = {"core": ["dso_node", "tso_node", "lapg_trainer"]} | {h: [h] for h in HOSTS}
        self.keystores = machine_keystores(folder / "keys", machines)
        keys = {m: ("--set", f"run.keystore={ks}") for m, ks in self.keystores.items()}
        core = launch_argv(
            *args,
            *core_args,
            "--set",
            external,
            *keys["core"],
            out_dir=folder / "core",
            scenario=scenario,
        )
        self.core = Proc(topo.wrap(topo.core, core), env, folder / "core.log")
        self._host_argv = [
            topo.wrap(
                topo.host(i),
                launch_argv(
                    *args,
                    *host_args,
                    *keys[name],
                    "--host",
                    name,
                    out_dir=folder / name,
                    scenario=scenario,
                ),
            )
            for i, name in enumerate(HOSTS)
        ]
        self._env = env
        self.hosts: list[Proc] = []
        if start_hosts:
            self.start_hosts()

    def start_hosts(self) -> None:
        """Start host ``i`` of :data:`HOSTS` in ``topo.host(i)``."""
        assert not self.hosts, "the hosts are already started"
        for name, argv in zip(HOSTS, self._host_argv, strict=True):
            self.hosts.append(Proc(argv, self._env, self.folder / f"{name}.log"))

    def wait(self, timeout_s: float) -> bool:
        """Wait for the DSO side and every host to end; False on timeout."""
        deadline = time.monotonic() + timeout_s
        for p in (self.core, *self.hosts):
            if p.wait(max(deadline - time.monotonic(), 0.1)) is None:
                return False
        return True

    def stop(self) -> None:
        for p in (*self.hosts, self.core):
            p.stop()

    def report(self) -> str:
        return "\n".join(f"--- {p.log.name}\n{p.output[-4000:]}" for p in (self.core, *self.hosts))

    def run_dir(self) -> Path:
        return Path(self.core.last_line())

    def host_dirs(self) -> list[Path]:
        return [Path(p.last_line()) for p in self.hosts]


def read_ev(folders: Sequence[Path]) -> pd.DataFrame:
    """ev.csv of one or more run folders, rows in (tick, ev_id) order (hosts append in any
    order)."""
    ev = pd.concat([pd.read_csv(f / "ev.csv") for f in folders], ignore_index=True)
    return ev.sort_values(["tick", "ev_id"], kind="stable").reset_index(drop=True)


def read_ticks(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "ticks.csv")


def tick_walls(dso_output: str) -> dict[int, float]:
    """Wall time (s since the epoch, the DSO's log stamp) at which each tick was solved."""
    return {int(m.group(2)) - 1: float(m.group(1)) for m in TICK_LINE.finditer(dso_output)}


def tick_latencies_s(dso_output: str) -> list[float]:
    """Wall seconds from one tick's solve to the next (the lockstep's period), ticks 1.."""
    walls = tick_walls(dso_output)
    ticks = sorted(walls)
    return [walls[b] - walls[a] for a, b in itertools.pairwise(ticks) if b == a + 1]


def missing_ticks(dso_output: str, host: str) -> list[int]:
    """Ticks at which the DSO had no dispatch of ``host`` by its deadline (its EVs idle)."""
    return sorted({int(m.group(1)) for m in MISSING_LINE.finditer(dso_output) if m[2] == host})


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) by linear interpolation (numpy's default)."""
    import numpy as np

    return float(np.percentile(np.asarray(values, dtype=float), q))
