"""Shared pytest set-up: make the pure domain modules of every ROS package importable.

The pure modules (everything but ``node.py``) import without a ROS graph; graph tests additionally
need the built workspace, which ``./scripts/test`` provides by sourcing ``scripts/env.sh``.
"""

from __future__ import annotations

import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
for pkg_dir in sorted((REPO_ROOT / "ros_ws" / "src").iterdir()):
    if (pkg_dir / "setup.py").exists() and str(pkg_dir) not in sys.path:
        sys.path.insert(0, str(pkg_dir))
