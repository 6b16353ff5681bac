"""The package's shared files (models/, config/, launch/): from the installed share directory
(``share/lander_guidance/``, as colcon installs it) when it holds them, else from the source tree."""
from __future__ import annotations

from pathlib import Path

PACKAGE = 'lander_guidance'
SOURCE_ROOT = Path(__file__).resolve().parents[1]  # holds lander_guidance/, lander_sim/ (the repo: also config/)


def shared_path(relative: str) -> Path:
    """``<share>/lander_guidance/<relative>`` if the package is installed and has it, else ``<repo>/<relative>``."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = Path(get_package_share_directory(PACKAGE)) / relative
        if installed.exists():
            return installed
    except Exception:  # not installed, or no ament index on this machine
        pass
    return SOURCE_ROOT / relative


def params_file(problem: str) -> Path:
    """The ROS 2 parameter file of the three nodes for ``problem``: ``config/<slug>.yaml`` ('quad-qc': quad_qc)."""
    return shared_path(f"config/{problem.replace('-', '_')}.yaml")
