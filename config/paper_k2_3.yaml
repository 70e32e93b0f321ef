# The paper's first case study (Section 4.4, Figure 6): k2 = 3.
# r1 = 1, r2 = 1/10000, c1a = 500 with c4a = -c2 r1 (26) and k1a = k1/r1 (29).
# Its closed loop has a pole near -2,059 rad/s: with ZOH and one sample of delay it is
# unstable at 1 kHz and at 2 kHz, stable from about 3 kHz; shipped at 10 kHz (largest
# stable delay 7 samples there).
/**/tmd_controller:
  ros__parameters:
    plant: {m1: 10.0, m2: 0.2, k1: 10.0, k2: 3.0, c1: 10.0, c2: 2.0, beta1: 0.0, beta2: 0.0}
    design: {r1: 1.0, r2: 0.0001, c1a: 500.0, beta1a: 0.0, use_recommended: true}
    control: {rate_hz: 10000.0, delay_steps: 1, force_limit: 1000.0, law: ida_pbc}
