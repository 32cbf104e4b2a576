# Robustness to inertia error (issue 14, item 3): every law with the chapter's gains (chosen for the
# section 4 arm, I = 1 kg m^2) on the same arm with its inertia from 0.25x to 4x.
#
#   tdc-hil study inertia --out /tmp/repro     # this sweep and the one below the TDE bound, one report
#   tdc-hil sweep configs/experiments/robust_inertia.yaml --out /tmp/repro
#
# The drive's overspeed trip stays (a loop that runs away faults the drive: the figure says so).
experiment:
  name: robust_inertia
  description: "Every law with the chapter's gains fixed, the plant's inertia 0.25x to 4x"
  duration: 6.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [pid, afc, ifbic, tdcivf, lugre]

plant:
  inertia: 1.0
  mass: 8.163
  length: 0.35
  gravity: 9.8
  spring: 10.0
  viscous: 10.0
  coulomb: 20.0
  substep_hz: 10000

drive:
  torque_limit: 300.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0
  encoder_counts_per_rev: 1048576

trajectory:
  kind: quintic
  points: [0.0, 0.1, -0.1, 0.1, -0.1, 0.1, -0.1, 0.0, 0.0]   # Table 1, rad
  segment_duration: 0.75

controllers:
  pid:
    k: 1000.0
    td: 0.05
    ti: 0.2
  afc:
    k: 1000.0
    td: 0.05
    ti: 0.2
    eta: 0.001
    alpha: 0.7
    degree: 1
  ifbic:
    mbar: 0.1
    omega_d: 10.0
    zeta: 1.0
  tdcivf:
    mbar: 0.1
    gamma: 50.0
    omega_d: 10.0
    zeta: 1.0
  lugre:
    k: 1000.0
    td: 0.05
    ti: 0.2

sweep:
  figure: "robustness: inertia error"
  parameter: plant.inertia
  values: [0.25, 0.354, 0.5, 0.707, 1.0, 1.414, 2.0, 2.828, 4.0]
  controllers: [pid, afc, ifbic, tdcivf, lugre]
