"""tmd-tune end to end: local Dask cluster, a real `dask scheduler` + two `dask worker`s, a killed worker."""
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
import yaml

from tmd_control.core.design import make_design
from tmd_control.core.params import config_from_dict, load_yaml
from tmd_control.tools import tune

BIN = os.path.dirname(sys.executable)
SMALL = {"budget": 64, "finalists": 3, "realisations": 2, "draws": 2, "lanes_per_unit": 2, "duration": 2.0}


def _scenario(tmp_path, **extra):
    from tmd_control.core.scenario import default_scenario

    doc = default_scenario()
    doc["tmd_tune"] = {"ros__parameters": {**SMALL, **extra}}
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    return str(path)


def _comparable(res):
    return {k: v for k, v in res.items() if k not in ("time_linear_s", "time_nonlinear_s", "workers", "scenario")}


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def local_result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tune_local")
    res = tune.tune(_scenario(tmp), seed=3, out=str(tmp / "out"), quiet=True)
    return tmp, res


@pytest.mark.timeout(240)
def test_local_tune_writes_a_parameter_file_the_design_tool_reads(local_result):
    tmp, res = local_result
    out = tmp / "out"
    cfg = config_from_dict(load_yaml(str(out / "tuned.yaml")))
    d = make_design(cfg)
    assert d.valid  # every check, incl. the sampled loop at 1 kHz with one sample of delay
    chosen = next(r for r in res["designs"] if r["name"] == res["chosen"])
    default = next(r for r in res["designs"] if r["name"] == "default")
    assert chosen["design"]["r2"] == pytest.approx(cfg.design.r2, rel=1e-12)
    assert chosen["score_db"] <= default["score_db"]  # the default is in the pool: never worse
    assert d.sampled.max_stable_delay_steps >= 1 + 2  # the stated delay margin
    assert chosen["radius_box"] < 1.0
    assert (out / "front.png").stat().st_size > 1000
    run = yaml.safe_load((out / "scenario.yaml").read_text())  # what tmd-run plays: the tuned design
    assert run["tmd_controller"]["ros__parameters"]["design"] == yaml.safe_load(
        (out / "tuned.yaml").read_text())["tmd_controller"]["ros__parameters"]["design"]
    assert "tmd_tune" not in run and "disturbance" in run["tmd_plant_sim"]["ros__parameters"]
    text = (out / "report.md").read_text()
    assert "front.png" in text and "seed 3" in text and "default" in text and "paper" in text
    paper = next(r for r in res["designs"] if r["name"] == "paper")
    assert not paper["feasible"]  # r2 = 1e-4 is unstable at 1 kHz with one sample of delay


def _start(args, log):
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _kill(p):
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait(10)


@pytest.mark.timeout(300)
def test_remote_scheduler_equals_local_even_when_a_worker_is_killed(local_result, tmp_path):
    from dask.distributed import Client

    _, local = local_result
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = []
    log = open(tmp_path / "dask.log", "w")
    try:
        procs.append(_start([os.path.join(BIN, "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                             "--no-dashboard"], log))
        for i in range(2):
            procs.append(_start([os.path.join(BIN, "dask"), "worker", addr, "--nthreads", "1", "--no-dashboard",
                                 "--name", f"w{i}"], log))
        deadline = time.monotonic() + 90
        while True:  # the scheduler takes a moment to listen
            try:
                with Client(addr, timeout="5s") as c:
                    c.wait_for_workers(2, timeout=60)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        out = tmp_path / "out"
        run = subprocess.Popen([os.path.join(BIN, "tmd-tune"), _scenario(tmp_path), "--seed", "3", "--scheduler", addr,
                                "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
        procs.append(run)
        lines, killed = [], False
        for line in run.stdout:
            lines.append(line)
            if not killed and "[nonlinear] 1/" in line:
                _kill(procs[1])  # SIGKILL worker w0 (and its nanny) in the middle of the stage
                killed = True
        assert run.wait(120) == 0, "".join(lines)
        assert killed, "".join(lines)
        remote = json.loads((out / "result.json").read_text())
        assert _comparable(remote) == _comparable(local)
        log.flush()
        seen = [ln for ln in (tmp_path / "dask.log").read_text().splitlines() if "Remove worker" in ln]
        assert any("name: w0" in ln for ln in seen)  # the scheduler saw w0 die before the stage ended
        units = [ln for ln in lines if "[nonlinear]" in ln]
        total = int(units[-1].split("]")[1].split("/")[1].split()[0])
        assert len(units) == total  # every unit once: none lost, none counted twice
    finally:
        for p in reversed(procs):
            _kill(p)
        log.close()


def test_bad_inputs_give_a_clear_message_and_exit_1(tmp_path, capsys):
    assert tune.main([str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 1
    assert "unusable" in capsys.readouterr().err
    bad = _scenario(tmp_path, strok_max=0.01)
    assert tune.main([bad, "--out", str(tmp_path / "o")]) == 1
    assert "unknown setting(s) ['strok_max']" in capsys.readouterr().err
    ident = tmp_path / "ident.json"
    ident.write_text(json.dumps({"parameters": {"m1": {"estimate": 10.0, "ci95": [-1.0, 11.0]}}}))
    assert tune.main([_scenario(tmp_path), "--plant-from", str(ident), "--out", str(tmp_path / "o")]) == 1
    assert "m1 ci95 lower end -1.0 must be > 0" in capsys.readouterr().err
