# Where TDE goes unstable (issue 14, item 3): IFBIC and TDCIVF on the section 4 arm with Mbar swept
# past the TDE condition |1 - Mbar / I| < 1 (Mbar < 2 I for the continuous-time approximation); PID,
# which has no Mbar, runs once as a reference. The discrete loop's bound for this plant and its
# integration is tdc_hil/study/theory.py's prediction (2.19 I for IFBIC at no delay).
#
#   tdc-hil study tde-boundary --out /tmp/repro   # I = 0.5, 1, 2 and a 1 ms command delay, one report
#   tdc-hil sweep configs/experiments/robust_tde_boundary.yaml --out /tmp/repro
#
# A loop past its bound grows until its commands saturate at the clamp (experiment.command_limit,
# 250 Nm): that is what the study calls unstable. The link is impaired only by the study's delay case.
experiment:
  name: robust_tde_boundary
  description: "IFBIC and TDCIVF with Mbar past the TDE stability bound"
  duration: 6.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [pid, ifbic, tdcivf]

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

runtime:
  late_replies: use

link:
  impairment:
    seed: 1
    command:
      delay: 0.0
    reply:
      delay: 0.0

sweep:
  figure: "robustness: TDE stability bound"
  parameter: controller.mbar
  values: [1.5, 1.8, 1.9, 2.0, 2.05, 2.1, 2.15, 2.2, 2.25, 2.3, 2.5]
  controllers: [pid, ifbic, tdcivf]
