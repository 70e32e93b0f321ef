# Default controller design for the paper's plant (k2 = 3), valid at 1 kHz with one
# sample of delay.
#
# How it was chosen: under (26) and (29) the closed loop depends only on r1/r2 and c1a.
# A grid over r1 in {1..20}, r2 in {3e-4..0.1}, c1a in {2..500} was scored with the
# sampled-data model at 1 kHz, one sample of delay, keeping designs that stay stable with
# at least 3 samples of delay; score = RMS of z1 against the passive TMD for broadband F
# and for floor motion in 0.2-5 Hz. r1 = 1, r2 = 1e-3, c1a = 50 gives -7.1 dB (F) and
# -13.3 dB (floor band) and stays stable up to 7 samples of delay; the paper's own
# r2 = 1e-4 needs about 3 kHz. Run `tmd-design config/controller.yaml` for every number.
tmd_controller:
  ros__parameters:
    plant: {m1: 10.0, m2: 0.2, k1: 10.0, k2: 3.0, c1: 10.0, c2: 2.0, beta1: 0.0, beta2: 0.0}
    design: {r1: 1.0, r2: 0.001, c1a: 50.0, beta1a: 0.0, use_recommended: true}
    control: {rate_hz: 1000.0, delay_steps: 1, force_limit: 200.0, law: ida_pbc}
