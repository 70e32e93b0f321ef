# Default controller design for the paper's plant (k2 = 3), valid at 1 kHz with one
# sample of delay (stable up to 7 samples).
#
# How it was chosen: c4a = -c2 r1 (26) as the paper recommends; r1 = 1, r2 = 1e-3 (r2 near
# 1e-3 keeps the fast pole near -220 rad/s, comfortable at 1 kHz: the paper's r2 = 1e-4
# needs about 3 kHz). Then k1a and c1a were scored with the sampled-data model at 1 kHz,
# one sample of delay: RMS z1 against the passive TMD for broadband F and for floor
# motion in 0.2-5 Hz, and the peak of |Gz|. The paper's k1a = k1/r1 (29) keeps the static
# gain of F -> z1 but leaves an overdamped creep (poles near -0.12 rad/s) that force
# pulses excite; k1a = 4 k1/r1 with c1a = 100 gives -16.1 dB (F), -7.3 dB (floor band),
# |Gz| peak +3.0 dB (as with (29)), and -13.9 dB RMS z1 in tmd-run's default scenario.
# `tmd-design config/controller.yaml` prints every number.
/**/tmd_controller:
  ros__parameters:
    plant: {m1: 10.0, m2: 0.2, k1: 10.0, k2: 3.0, c1: 10.0, c2: 2.0, beta1: 0.0, beta2: 0.0}
    design: {r1: 1.0, r2: 0.001, c1a: 100.0, c4a: -2.0, k1a: 40.0, beta1a: 0.0, use_recommended: false}
    control: {rate_hz: 1000.0, delay_steps: 1, force_limit: 200.0, law: ida_pbc}
    # Real-time settings of the loop thread (as ros2_control's controller manager: it tries
    # SCHED_FIFO and warns when it cannot). Measured with test/bench/rig_timing.py (the full
    # rig, 20 s, this 2-core machine; docs/benchmarks.md "Timing"): SCHED_FIFO 80 on CPU 1 with mlockall
    # cut the controller's period error p99 from 1,613 to 256 µs and its overruns from 748 to
    # 24 against the normal scheduler; a 300 µs busy-wait before each tick (TMD_LOOP_SPIN_US=300)
    # brings p99 to 106 µs but doubles the controller's CPU (23 → 43 % of a core), so it is off.
    # Without permission (no CAP_SYS_NICE / rtprio limit, no CAP_IPC_LOCK) the node warns and
    # runs on the normal scheduler; priority 0 chooses that explicitly. One rig per machine:
    # several rigs with these settings pin all their loops to the same two CPUs under SCHED_FIFO
    # (three plants took CPU 0 whole and starved every normal thread); give each rig its own
    # CPUs, or priority 0.
    # helper_nice -10: the executor, diagnostics and report threads and Fast DDS's threads of this
    # process, so that other load does not preempt them while the loop waits for the GIL they hold
    # or the samples they deliver (test/bench/tuning_storm.py; no benefit measurable in this
    # machine's noise).
    # middleware_priority 60: Fast DDS's threads of this process (dds.*: the shared-memory listener
    # that delivers the sensor samples) at SCHED_FIFO 60, below the loop's 80 and the plant's 70.
    # At niceness -10 they waited behind other load: 351-742 stale-input ticks in a 20 s run under
    # load 5-9, transport latency up to 100 ms; at SCHED_FIFO 60, 0 stale ticks, latency max 3.6-8 ms
    # (test/bench/rig_timing.py, docs/ctick.md).
    realtime: {priority: 80, cpu: 1, lock_memory: true, helper_nice: -10, middleware_priority: 60}
