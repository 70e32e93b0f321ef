"""colcon build of the package: ament_python, ament index entry, executables in lib/tmd_control."""
import os
import shutil
import subprocess
import sys

import pytest

from ros_helpers import ROOT

pytestmark = pytest.mark.timeout(300)
EXECUTABLES = ("controller", "plant_sim", "recorder", "live")


def test_colcon_build_installs_the_executables(tmp_path):
    colcon = os.path.join(os.path.dirname(sys.executable), "colcon")
    if not os.path.exists(colcon):
        colcon = shutil.which("colcon")
    assert colcon, "colcon is a test dependency: pip install -e '.[test]'"
    src = tmp_path / "ws" / "src" / "tmd_control"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "install", "log", "out", "bags", "__pycache__", "*.egg-info", ".pytest_cache",
        ".hypothesis", "node_modules"))
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"])
    listed = subprocess.run([colcon, "list"], cwd=tmp_path / "ws", env=env, capture_output=True, text=True,
                            timeout=120)
    assert "(ros.ament_python)" in listed.stdout, listed.stdout + listed.stderr
    r = subprocess.run([colcon, "build"], cwd=tmp_path / "ws", env=env, capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    install = tmp_path / "ws" / "install" / "tmd_control"
    for exe in EXECUTABLES:
        path = install / "lib" / "tmd_control" / exe
        assert path.exists() and os.access(path, os.X_OK), exe
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / "tmd_control").exists()
    assert (install / "share" / "tmd_control" / "config" / "controller.yaml").exists()
    assert (install / "share" / "tmd_control" / "config" / "foxglove" / "rig.json").exists()  # tmd-live's layout
