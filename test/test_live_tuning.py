"""Live tuning's parts without a node: the rate limit on a fake clock, the refusal rules, the
whole swap, the throttled log and the newest-only design report."""
import threading
from types import SimpleNamespace

import pytest

from ros_helpers import paper_values

from tmd_control.core.controller import ControllerCore, active_from_params, derive_for_tuning
from tmd_control.runtime.design_worker import WorkerError
from tmd_control.ros.live_tuning import DesignReports, LiveTuning, RateLimit


class FakeClock:
    def __init__(self, t=0.0):
        self.t, self.slept = t, []

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.slept.append(dt)
        self.t += dt


class Log:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(("info", text))

    def warning(self, text):
        self.lines.append(("warn", text))

    def error(self, text):
        self.lines.append(("error", text))


class InProcessWorker:
    """The derivation the worker process runs, called here (the process is only its transport)."""

    def __init__(self, fail=None):
        self.fail, self.closed = fail, False

    def call(self, values):
        if self.fail:
            raise self.fail
        try:
            return derive_for_tuning(values)
        except Exception as e:  # the worker sends a refusal back as ValueError(text)
            raise ValueError(str(e)) from None

    def close(self):
        self.closed = True


def p(name, value):
    return SimpleNamespace(name=name, value=value)


def test_rate_limit_spaces_requests_by_min_interval():
    clock = FakeClock()
    rl = RateLimit(0.5, clock, clock.sleep)
    assert rl.wait() == 0.0  # the first: at once
    clock.t += 0.1
    assert rl.wait() == pytest.approx(0.4)  # 0.1 s after it: sleeps the 0.4 s left
    assert clock.t == pytest.approx(0.5)
    clock.t = 2.0
    assert rl.wait() == 0.0  # 1.5 s after the last: at once
    assert rl.wait() == pytest.approx(0.5)  # back to back: a whole interval
    assert clock.slept == [pytest.approx(0.4), pytest.approx(0.5)]


def tuning(allow=True, worker=None, clock=None):
    reports = SimpleNamespace(queued=[], close=lambda: None)
    reports.queue = reports.queued.append
    lt = LiveTuning(Log(), allow, 0.5, {"design.c1a", "control.force_limit"}, reports, clock or FakeClock())
    core = ControllerCore(active_from_params(paper_values()))
    lt.worker = worker or InProcessWorker()  # start() would spawn the worker process
    lt.start(core, paper_values(**{"control.force_limit": 200.0}))
    return lt, core, reports


def test_not_configured_is_not_rate_limited_and_validated_at_configure():
    lt = LiveTuning(Log(), True, 0.5, {"design.c1a"}, SimpleNamespace(close=lambda: None), FakeClock())
    clock = lt.rate_limit.clock
    lt.rate_limit.sleep = clock.sleep
    for _ in range(3):
        lt.before_set([p("design.c1a", 60.0)])
    assert clock.slept == []
    assert lt.on_set([p("design.c1a", 60.0)]).successful


def test_accepted_change_swaps_the_whole_design_and_queues_its_report():
    lt, core, reports = tuning()
    old = core.active
    r = lt.on_set([p("design.c1a", 60.0)])
    assert r.successful
    assert core.active is not old and core.active.design.params.c1a == 60.0
    assert core.active.force_limit == 200.0  # the rest of the design is the running one
    assert lt.values["design.c1a"] == 60.0 and lt.counts == {"accepted": 1, "refused": 0, "worker_errors": 0}
    assert reports.queued == [core.active.design]


def test_refusals_keep_the_running_design():
    lt, core, reports = tuning()
    old = core.active
    r = lt.on_set([p("design.r2", -1.0)])  # r2 must be positive: the derivation refuses it
    assert not r.successful and "r2" in r.reason
    assert core.active is old and lt.values["design.r2"] == 1e-3 and lt.counts["refused"] == 1
    lt.worker = InProcessWorker(fail=WorkerError("design worker did not answer within 10 s"))
    r = lt.on_set([p("design.c1a", 60.0)])
    assert not r.successful and "did not answer" in r.reason and lt.counts["worker_errors"] == 1
    assert core.active is old and reports.queued == []
    off, _, _ = tuning(allow=False)
    r = off.on_set([p("design.c1a", 60.0)])
    assert not r.successful and "tuning.allow_runtime is false: ['design.c1a']" in r.reason
    no_worker, _, _ = tuning()
    no_worker.worker = None
    assert no_worker.on_set([p("design.c1a", 60.0)]).reason == "live tuning is off"


def test_outcome_log_is_throttled_to_one_line_per_half_second():
    clock = FakeClock()
    lt, _, _ = tuning(clock=clock)
    for c1a in (60.0, 61.0, 62.0):  # three at once: one line
        lt.on_set([p("design.c1a", c1a)])
    clock.t = 0.6
    lt.on_set([p("design.c1a", 63.0)])
    assert [level for level, _ in lt.logger.lines] == ["info", "info"]
    assert lt.logger.lines[1][1].endswith("(2 more changes since the last line)")


def test_report_of_an_overtaken_design_is_skipped():
    published, calls, release = [], [], threading.Event()

    class Reporter:
        def call(self, design):
            calls.append(design)
            if design == "d1":
                release.wait(5)  # d2 and d3 are queued while d1's report is computed
            return f"report {design}"

        def close(self):
            pass

    reports = DesignReports(published.append, Log())
    reports.reporter = Reporter()
    reports.start()
    reports.queue("d1")
    while not calls:
        threading.Event().wait(0.001)
    reports.queue("d2")
    reports.queue("d3")  # replaces d2, never computed
    release.set()
    for _ in range(5000):
        if published:
            break
        threading.Event().wait(0.001)
    reports.stop()
    assert calls == ["d1", "d3"] and published == ["report d3"]
