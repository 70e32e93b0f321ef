"""The machine's own period error: a bare C loop on absolute 1 ms deadlines, as the C tick sleeps.

    python test/bench/wake_latency.py [--seconds 20] [--cpu 1] [--priority 80]

The C tick's loop sleeps with clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) to each deadline
and does ~50 µs of work; this loop does the same with no work at all, pinned and at SCHED_FIFO
like the controller's loop (config/controller.yaml: CPU 1, priority 80), and prints how late it
woke (p50 / p99 / max [µs], and how many wake-ups were over 1 ms late: what an overrun is at
1 kHz). Run on an idle machine, it is the floor under the rig's period error there (run it just
before or after rig_timing.py, whose probes are the same idea at 2 ms resolution). Needs gcc.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

LOOP_C = r"""
#define _GNU_SOURCE
#include <pthread.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static int cmp(const void *a, const void *b) {
  long x = *(const long *)a, y = *(const long *)b;
  return (x > y) - (x < y);
}
int main(int argc, char **argv) {
  long n = atol(argv[1]);
  int cpu = atoi(argv[2]), prio = atoi(argv[3]);
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  if (sched_setaffinity(0, sizeof set, &set)) perror("affinity");
  struct sched_param p = {.sched_priority = prio};
  if (prio > 0 && sched_setscheduler(0, SCHED_FIFO, &p)) perror("SCHED_FIFO");
  long *late = malloc(n * sizeof *late);
  struct timespec next, now;
  clock_gettime(CLOCK_MONOTONIC, &next);
  long long t0 = next.tv_sec * 1000000000LL + next.tv_nsec + 1000000;
  for (long k = 0; k < n; k++) {
    long long d = t0 + k * 1000000LL;
    next.tv_sec = d / 1000000000LL;
    next.tv_nsec = d % 1000000000LL;
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL)) {
    }
    clock_gettime(CLOCK_MONOTONIC, &now);
    late[k] = (long)(now.tv_sec * 1000000000LL + now.tv_nsec - d);
  }
  long over = 0;
  for (long k = 0; k < n; k++) over += late[k] > 1000000;
  qsort(late, n, sizeof *late, cmp);
  printf("%.1f %.1f %.1f %ld\n", late[n / 2] / 1e3, late[(long)(n * 0.99)] / 1e3, late[n - 1] / 1e3, over);
  return 0;
}
"""


def build(tmp: str) -> str:
    src, exe = os.path.join(tmp, "loop.c"), os.path.join(tmp, "loop")
    with open(src, "w") as f:
        f.write(LOOP_C)
    subprocess.run(["gcc", "-O2", "-o", exe, src], check=True)
    return exe


def run_loop(exe: str, seconds: float, cpu: int, priority: int) -> str:
    out = subprocess.run([exe, str(int(seconds * 1000)), str(cpu), str(priority)], capture_output=True, text=True,
                         timeout=seconds + 30, check=True).stdout.split()
    p50, p99, worst, over = out
    return f"wake-up late p50 / p99 / max {p50} / {p99} / {worst} µs, {over} over 1 ms"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--cpu", type=int, default=1)
    ap.add_argument("--priority", type=int, default=80)
    a = ap.parse_args()
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        exe = build(tmp)
        print(f"bare C loop, 1 kHz, CPU {a.cpu}, SCHED_FIFO {a.priority}, alone, {a.seconds:g} s: "
              + run_loop(exe, a.seconds, a.cpu, a.priority), flush=True)
    print(f"load average at end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
