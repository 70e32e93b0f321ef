# tmd-run's default scenario, on top of config/controller.yaml (design, the paper's plant) and
# config/plant.yaml (simulation): floor noise (5 mm RMS, 0.2-5 Hz) for 12 s and three 20 N force
# pulses, then 8 s at rest. The plant node gets the controller's plant section (one source).
/**/tmd_plant_sim:
  ros__parameters:
    sim: {mode: realtime, duration: 20.0, seed: 7, wait_for_recorder: true}
    disturbance:
      floor: "{type: noise, rms: 0.005, f_min: 0.2, f_max: 5.0, duration: 12.0, fade_out: 1.0}"
      force: "{type: pulse, amplitude: 20.0, width: 0.1, t0: 2.0, period: 4.0, count: 3, shape: half_sine}"
/**/tmd_recorder:
  ros__parameters:
    time: wall
