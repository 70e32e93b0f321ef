"""Start and stop the plant and the controller with SIGINT at random moments, 30 times.

SIGINT lands anywhere from the imports to the running loop, including while the plant
waits for a controller: every process must exit within 2 s of it, with status 0,
and print no traceback. (Python's own start-up, before the first line of a node module
runs, is the interpreter's: 0.15 s idle, 0.3 s and more on a loaded 2-core machine; a
SIGINT there gets Python's KeyboardInterrupt. The first SIGINT comes 0.5 s after the exec.)
"""
import os
import random
import signal
import subprocess
import time

import pytest

from ros_helpers import ROOT, executable

pytestmark = pytest.mark.timeout(150)
CYCLES, PARALLEL = 30, 3
CTRL_YAML = f"{ROOT}/config/controller.yaml"
PLANT_YAML = f"{ROOT}/config/plant.yaml"


def _cycle(tmp_path, i, rng):
    """Start both, SIGINT each at its own random moment; returns [(name, delay, status, seconds, log)]."""
    starts = {"plant": [executable("tmd-plant-sim"), "--ros-args", "--params-file", PLANT_YAML],
              "controller": [executable("tmd-controller"), "--ros-args", "--params-file", CTRL_YAML]}
    running = []
    for name, args in starts.items():
        log = tmp_path / f"{i}_{name}.log"
        p = subprocess.Popen(args, stdout=open(log, "w"), stderr=subprocess.STDOUT, cwd=ROOT,
                             start_new_session=True)
        running.append((name, p, log, time.monotonic() + rng.uniform(0.5, 3.0)))
    return running


def test_thirty_start_stop_cycles_exit_quickly_and_cleanly(tmp_path):
    rng = random.Random(8)
    problems, done = [], 0
    while done < CYCLES:
        batch = [p for i in range(done, min(CYCLES, done + PARALLEL)) for p in _cycle(tmp_path, i, rng)]
        done += PARALLEL
        pending = sorted(batch, key=lambda r: r[3])
        try:
            for name, p, log, at in pending:
                time.sleep(max(0.0, at - time.monotonic()))
                sent = time.monotonic()
                p.send_signal(signal.SIGINT)
                try:
                    code = p.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    code = None
                took = time.monotonic() - sent
                text = log.read_text(errors="replace")
                if code != 0 or took > 2.0 or "Traceback" in text or "terminate called" in text:
                    problems.append((log.name, code, round(took, 2), text[-400:]))
        finally:
            for _, p, _, _ in batch:
                if p.poll() is None:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(5)
    assert not problems, problems
