"""Graph-test helpers: an isolated ROS domain per test, the launcher as a real subprocess.

Every graph test gets its own ``ROS_DOMAIN_ID`` (unique per test process and test) and discovery
limited to localhost, so parallel runs and other graphs on the machine never cross-talk.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LAUNCH = REPO / "scripts" / "launch.py"
_domains = itertools.count()


def _need_workspace() -> None:
    try:
        import rclpy  # noqa: F401

        import tsodso_msgs.msg  # noqa: F401
    except ImportError as exc:
        pytest.fail(f"graph tests need the built workspace ({exc}): run them via ./scripts/test")


def fresh_domain() -> int:
    """A ROS domain (1..200) no other test of this run is using: under pytest-xdist each worker
    draws from its own share of the range, so two workers' graphs never meet."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    n_workers = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    span = 200 // n_workers
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    return 1 + (index % n_workers) * span + (os.getpid() * 7 + next(_domains) * 13) % span


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS domain of this test alone (1..200), set for this process and its children."""
    _need_workspace()
    domain = fresh_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    yield domain


class Launch:
    """``scripts/launch.py`` running as a subprocess, its output collected."""

    def __init__(self, args: list[str], out_dir: Path) -> None:
        self.out_dir = out_dir
        self.proc = subprocess.Popen(
            [sys.executable, "-u", str(LAUNCH), *args, "--out-dir", str(out_dir)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=REPO,
            start_new_session=True,
        )
        self.output = ""

    def wait(self, timeout_s: float) -> int:
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            out, _ = self.proc.communicate()
            self.output += out
            pytest.fail(f"launch.py did not finish in {timeout_s} s; output:\n{self.output}")
        self.output += out
        return self.proc.returncode

    def interrupt(self) -> None:
        self.proc.send_signal(signal.SIGINT)

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)

    def stop(self, grace_s: float = 30.0) -> None:
        """SIGINT first: the launcher then stops every node, each in its own process group (a
        SIGKILL of the launcher alone would leave them running, talking in the next test's
        graph); SIGKILL only if it has not ended after ``grace_s``."""
        if self.proc.poll() is not None:
            return
        self.interrupt()
        try:
            self.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.kill()
            self.proc.wait()

    def run_dir_guess(self) -> Path:
        """The run folder while the run is going (the only folder under out_dir)."""
        [path] = [p for p in self.out_dir.iterdir() if p.is_dir()]
        return path

    def run_dir(self) -> Path:
        lines = [line for line in self.output.strip().splitlines() if line.strip()]
        assert lines, "launch.py printed nothing"
        path = Path(lines[-1])
        assert path.is_dir() and path.parent == self.out_dir, (
            f"last line is not the run folder:\n{self.output}"
        )
        return path


@pytest.fixture
def launch(tmp_path: Path) -> Iterator[Callable[..., Launch]]:
    started: list[Launch] = []

    def start(*args: str) -> Launch:
        run = Launch(list(args), tmp_path / "runs")
        started.append(run)
        return run

    yield start
    for run in started:
        run.stop()


@pytest.fixture
def topology_of():
    """``topology_of(n_hosts, multicast)``: namespaces deleted after the test, whatever happens."""
    import netns

    why = netns.available()
    if why is not None:
        pytest.skip(f"edge tests need network namespaces: {why}")
    made: list[netns.Topology] = []

    def make(n_hosts: int, multicast: bool = True) -> netns.Topology:
        netns.sweep()
        t = netns.Topology(n_hosts, multicast=multicast)
        made.append(t)
        t.__enter__()
        return t

    yield make
    for t in made:
        t.close()
