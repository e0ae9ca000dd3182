"""scripts/bootstrap fails early, with one clear message, when a prerequisite is missing."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.fast

REPO = Path(__file__).resolve().parents[2]
BOOTSTRAP = REPO / "scripts" / "bootstrap"


def _run(env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_extra}
    return subprocess.run([str(BOOTSTRAP)], capture_output=True, text=True, env=env, timeout=60)


def test_wrong_python_version_is_named(tmp_path: Path) -> None:
    fake = tmp_path / "python3.10"
    fake.write_text("#!/bin/sh\necho 3.10\n")
    fake.chmod(0o755)
    proc = _run({"TSODSO_PYTHON": str(fake), "TSODSO_ROS": "wheels"})
    assert proc.returncode == 1
    assert "Python 3.10" in proc.stderr and "CPython 3.11" in proc.stderr
    assert "fix: install Python 3.11" in proc.stderr


def test_missing_system_ros_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "no-ros"  # a prefix without ROS, whatever this machine has installed
    proc = _run({"TSODSO_ROS": "system", "TSODSO_SYSTEM_ROS": str(missing)})
    assert proc.returncode == 1
    assert f"{missing}/setup.bash does not exist" in proc.stderr


def test_unknown_mode_and_option() -> None:
    proc = _run({"TSODSO_ROS": "conda"})
    assert proc.returncode == 1 and "TSODSO_ROS='conda'" in proc.stderr
    proc = subprocess.run(
        [str(BOOTSTRAP), "--frobnicate"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 1 and "unknown option '--frobnicate'" in proc.stderr


def test_missing_compiler_is_named(tmp_path: Path) -> None:
    # A PATH holding everything bootstrap needs except the C compiler.
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in (
        "bash",
        "dirname",
        "cat",
        "sha256sum",
        "cut",
        "python3.11",
        "c++",
        "cmake",
        "make",
        "git",
        "env",
    ):
        found = subprocess.run(
            ["bash", "-c", f"command -v {tool}"], capture_output=True, text=True
        ).stdout.strip()
        if found:
            (bin_dir / tool).symlink_to(found)
    proc = _run({"PATH": str(bin_dir), "TSODSO_ROS": "wheels"})
    assert proc.returncode == 1
    assert "'cc' is not installed" in proc.stderr and "build-essential" in proc.stderr


def _numpy_dispatch(env: dict[str, str]) -> dict:
    """What a fresh interpreter of the venv reports of numpy's SIMD dispatch under ``env``."""
    code = (
        "import json, os, numpy; m = getattr(numpy, '_core', None) or numpy.core; "
        "d, f = m._multiarray_umath.__cpu_dispatch__, m._multiarray_umath.__cpu_features__; "
        "print(json.dumps({'dispatch': d, 'on': [x for x in d if f[x]], "
        "'env': os.environ.get('NPY_DISABLE_CPU_FEATURES')}))"
    )
    out = subprocess.run(
        [str(REPO / ".venv" / "bin" / "python"), "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=True,
    )
    return json.loads(out.stdout)


def test_every_python_of_the_venv_runs_numpy_without_its_avx512_kernels() -> None:
    """The venv's .pth turns numpy's AVX-512 kernels off before anything imports numpy, so the
    TSO's commitment is the same on an AVX-512 machine as on one without (they rounded
    differently and SCIP branched elsewhere); a value the user sets is kept."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NPY_")}
    seen = _numpy_dispatch(env)
    wide = [x for x in seen["dispatch"] if x.startswith(("AVX512", "X86_V4"))]
    assert wide and seen["env"] == " ".join(wide)  # the list names every such target
    assert not set(wide) & set(seen["on"])  # and none of them runs
    assert _numpy_dispatch({**env, "NPY_DISABLE_CPU_FEATURES": "X86_V3"})["env"] == "X86_V3"
    assert _numpy_dispatch({**env, "NPY_ENABLE_CPU_FEATURES": "X86_V3"})["env"] is None


def test_a_second_bootstrap_waits_for_the_first() -> None:
    """Two jobs started together (two evaluations on a changed checkout) must not both build
    ros_ws/: their colcon runs collided on the same symlinks. While one bootstrap holds the lock
    another waits, and returns once it is free."""
    import fcntl

    lock = REPO / ".tsodso-bootstrap.lock"
    with lock.open("w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        waiting = subprocess.Popen([str(BOOTSTRAP)], stdout=subprocess.PIPE, text=True)
        try:
            with pytest.raises(subprocess.TimeoutExpired):
                waiting.wait(timeout=5)  # the checkout is built: alone it returns in about 1 s
        finally:
            fcntl.flock(held, fcntl.LOCK_UN)
    out, _ = waiting.communicate(timeout=120)
    assert waiting.returncode == 0 and "ready" in out
