# Scenario of the reference recording in bags/reference/ (lockstep, deterministic):
# a 1-40 Hz logarithmic force chirp of 5 N for 5 s, then 1 s at rest; floor at rest.
# Regenerate: tmd-run config/reference.yaml --mode lockstep --out /tmp/ref && cp -r /tmp/ref/run bags/reference
/**/tmd_controller:
  ros__parameters:
    plant: {m1: 10.0, m2: 0.2, k1: 10.0, k2: 3.0, c1: 10.0, c2: 2.0, beta1: 0.0, beta2: 0.0}
    design: {r1: 1.0, r2: 0.001, c1a: 100.0, c4a: -2.0, k1a: 40.0, beta1a: 0.0, use_recommended: false}
    control: {rate_hz: 1000.0, delay_steps: 1, force_limit: 200.0, law: ida_pbc, mode: lockstep}
/**/tmd_plant_sim:
  ros__parameters:
    plant: {m1: 10.0, m2: 0.2, k1: 10.0, k2: 3.0, c1: 10.0, c2: 2.0, beta1: 0.0, beta2: 0.0}
    sim: {mode: lockstep, rate_hz: 1000.0, duration: 6.0, seed: 3, wait_for_recorder: true}
    disturbance:
      floor: ""
      force: "{type: chirp, amplitude: 5.0, f0: 1.0, f1: 40.0, duration: 5.0}"
/**/tmd_recorder:
  ros__parameters:
    time: sim
