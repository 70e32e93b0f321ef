"""Start and stop the plant and the controller with SIGINT at random moments, 30 times.

SIGINT lands anywhere from the imports to the running loop, including while the plant
waits for a controller: every process must exit with status 0 and print no traceback, none
may hang (HANG_S: its threads' stacks are printed), and the exits must be quick as a whole
(their median under SLOW_MEDIAN_S): a tight bound on each exit cannot tell a slow stop from
a loaded machine. (Python's own start-up, before the first line of a node module runs, is
the interpreter's: 0.15 s idle, more than 0.5 s on a loaded 2-core machine; a SIGINT there
gets Python's KeyboardInterrupt or a "Fatal Python error". So each SIGINT comes at a random
moment up to 2.5 s after the node's code took the signals over: its first line,
``quiet_until_running``, installs a SIGTERM handler, which the interpreter's default never
does; /proc shows it.)
"""
import os
import random
import signal
import subprocess
import time

import pytest

from ros_helpers import ROOT, executable

pytestmark = pytest.mark.timeout(240)
# one rig at a time: the shipped real-time settings pin every plant's loop to CPU 0 and every
# controller's to CPU 1 under SCHED_FIFO; three rigs at once saturated CPU 0 with FIFO threads
# (3 x 28 %, plus their catch-up) and starved the normal threads of all six processes for
# seconds (a controller took over 5 s to see its SIGINT in CI)
CYCLES, PARALLEL = 30, 1
#: an exit this long after SIGINT is a hang, not a loaded machine: the node's own last resort (a
#: stop stuck for 8 s dumps the stacks and exits 1, tmd_control.ros.process) is well inside it
HANG_S = 15.0
#: the median exit of the 60 [s]: a stop takes milliseconds to about a second on a loaded machine
SLOW_MEDIAN_S = 2.0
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
        running.append((name, p, log, rng.uniform(0.0, 2.5)))
    return running


def _catches_sigterm(pid: int) -> bool:
    """True once the process has a SIGTERM handler (the node's code runs: quiet_until_running)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            caught = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _signal_and_watch(batch, problems: list, exits: list, timeout: float = 60.0) -> None:
    """SIGINT each process its random delay after its code took the signals over; note each
    that hangs (its stacks then), exits with a status other than 0 or prints a traceback, and
    each exit's time after the SIGINT in ``exits``."""
    waiting = list(batch)  # (name, p, log, delay)
    due, sent = [], []     # (at, name, p, log), (when, name, p, log)
    end = time.monotonic() + timeout
    while (waiting or due or sent) and time.monotonic() < end:
        now = time.monotonic()
        for r in list(waiting):
            if _catches_sigterm(r[1].pid) or r[1].poll() is not None:
                waiting.remove(r)
                due.append((now + r[3], r[0], r[1], r[2]))
        for r in [r for r in due if r[0] <= now]:
            due.remove(r)
            r[2].send_signal(signal.SIGINT)
            sent.append((time.monotonic(), *r[1:]))
        for r in list(sent):
            when, name, p, log = r
            code = p.poll()
            if code is None and now - when < HANG_S:
                continue
            sent.remove(r)
            took = time.monotonic() - when
            if code is None:  # a hang: ask for every thread's stack (run_node's faulthandler on SIGUSR1)
                p.send_signal(signal.SIGUSR1)
                time.sleep(1.0)
            else:
                exits.append((round(took, 3), log.name))
            text = log.read_text(errors="replace")
            if code != 0 or "Traceback" in text or "terminate called" in text:
                problems.append((log.name, code, round(took, 2), text[-400:] if code is not None else text[-6000:]))
        time.sleep(0.002)
    assert not (waiting or due or sent), f"processes still running after {timeout:g} s: {waiting + due + sent}"


def test_thirty_start_stop_cycles_exit_quickly_and_cleanly(tmp_path):
    rng = random.Random(8)
    problems, exits, done = [], [], 0
    while done < CYCLES:
        batch = [p for i in range(done, min(CYCLES, done + PARALLEL)) for p in _cycle(tmp_path, i, rng)]
        done += PARALLEL
        try:
            _signal_and_watch(batch, problems, exits)
        finally:
            for _, p, _, _ in batch:
                if p.poll() is None:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(5)
    assert not problems, problems
    took = sorted(t for t, _ in exits)
    median = took[len(took) // 2]
    print(f"exit times after SIGINT [s]: median {median}, p90 {took[int(0.9 * len(took))]}, max {took[-1]}")
    assert len(took) == 2 * CYCLES and median < SLOW_MEDIAN_S, \
        f"exit times after SIGINT: median {median} s, p90 {took[int(0.9 * len(took))]} s, " \
        f"slowest {exits and max(exits)}"


def _group(pgid: int) -> list[str]:
    """The processes of process group ``pgid`` (zombies included): 'pid ppid stat args' lines."""
    out = subprocess.run(["ps", "-eo", "pid=,ppid=,pgid=,stat=,args="], capture_output=True, text=True).stdout
    return [" ".join(f[:2] + f[3:]) for f in (line.split() for line in out.splitlines()) if f[2] == str(pgid)]


@pytest.mark.timeout(120)
def test_ctrl_c_after_a_live_parameter_change_leaves_nothing_in_the_process_group(tmp_path):
    # a live change starts the design worker and the report worker (and multiprocessing's tracker)
    from rcl_interfaces.srv import SetParameters
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from ros_helpers import Ros, call_service, wait_for

    log = tmp_path / "controller.log"
    p = subprocess.Popen([executable("tmd-controller"), "--ros-args", "--params-file", CTRL_YAML],
                         stdout=open(log, "w"), stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)
    ros = Ros()
    try:
        cli = ros.add(Node("tuning_client", context=ros.context)).create_client(
            SetParameters, "/tmd_controller/set_parameters")
        assert cli.wait_for_service(timeout_sec=60), log.read_text()
        for c1a in (60.0, 70.0):
            answer = call_service(cli, SetParameters.Request(parameters=[Parameter("design.c1a", value=c1a)
                                                                         .to_parameter_msg()]))
            assert answer is not None and answer.results[0].successful, log.read_text()
        assert wait_for(lambda: len(_group(p.pid)) >= 3, 30), _group(p.pid)  # node, worker(s), tracker
        before = _group(p.pid)
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C in a terminal
        assert p.wait(20) == 0, log.read_text()[-2000:]
        # the node's children are gone when it exits, none a zombie
        after = _group(p.pid)  # at once: a child the node did not reap is left for PID 1, which reaps late
        assert not after, (before, after)
    finally:
        ros.close()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
