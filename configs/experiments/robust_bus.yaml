# Robustness to the bus (issue 14, item 3): every law on the section 4 arm and trajectory
# (paper_s4.yaml) over an impaired link (link.impairment, tdc_hil/wire/impairment.py), lockstep:
# the impairment acts in simulated time, so each case is exact and repeatable. The laws keep their
# own L = 1 ms (eq. 24's differences and TDE's tau(t - L)) whatever the loop's true delay is.
#
#   tdc-hil study bus --out /tmp/repro        # this sweep and its siblings (reply delay, jitter, loss,
#                                              # bursty loss, reordering), one report
#   tdc-hil sweep configs/experiments/robust_bus.yaml --out /tmp/repro   # the command delay alone
#
# A late reply is the newest sample (runtime.late_replies: use): over a link with whole periods of
# latency every sample answers an older command. The drive's trips are widened (a TDE loop pushed past
# its delay margin saturates at the command clamp; the figure is its error, not a fault).
experiment:
  name: robust_bus
  description: "Every law against the link's command delay (whole and fractional periods), laws' L = 1 ms"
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
  figure: "robustness: bus delay"
  parameter: link.impairment.command.delay
  values: [0.0, 0.0005, 0.001, 0.0015, 0.002, 0.0025, 0.003, 0.0035, 0.004, 0.0045, 0.005]
  controllers: [pid, afc, ifbic, tdcivf, lugre]
