"""The C tick is an optional extension: without a compiler the build says why and succeeds, and the
node then runs the Python tick, saying why once."""
import os
import shutil
import subprocess
import sys

import pytest

from ros_helpers import ROOT

pytestmark = pytest.mark.timeout(120)


def test_without_a_compiler_the_build_succeeds_and_says_why(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "install", "log", "out", "bags", "__pycache__", "*.egg-info", ".pytest_cache",
        ".hypothesis", "*.so"))
    env = dict(os.environ, CC="/bin/false", LDSHARED="/bin/false")
    r = subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace"], cwd=src, env=env,
                       capture_output=True, text=True, timeout=100)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "the C tick was not built" in r.stderr and "the nodes run the Python tick" in r.stderr, r.stderr
    assert not list((src / "tmd_control" / "ros").glob("_ctick*.so"))


def test_without_the_extension_the_realtime_loop_runs_the_python_tick(monkeypatch):
    from ros_helpers import paper_values

    from tmd_control.core.controller import active_from_params
    from tmd_control.ros import ctick

    monkeypatch.setattr(ctick, "_ctick", None)
    monkeypatch.setattr(ctick, "BUILD_PROBLEM", "the C tick is not built (No module named '_ctick')")
    why = ctick.unavailable("c", active_from_params(paper_values()))
    assert why.startswith("the C tick is not built") and "running the Python tick" in why
