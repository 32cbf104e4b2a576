# Reproduces Fig. 12 of Jin, Kang & Chang (2008), section 4: PID (eq. 38), PID + AFC (sec. 4.1)
# and TDCIVF (eqs. 39-40) on the single arm with friction, Table 1 trajectory. (a) the desired
# trajectory, (b) the tracking errors (dotted PID, dashed PID + AFC, solid TDCIVF). The chapter's
# claim: TDCIVF's error is the smallest, then AFC's, then PID's. No parameter: one case per law.
# Same settings as paper_s4.yaml (Table 1's lost time row: 8 quintic segments of 0.75 s).
#
#   tdc-hil sweep configs/experiments/paper_fig12_afc.yaml
experiment:
  name: paper_fig12_afc
  description: "Fig. 12: PID vs PID + AFC vs TDCIVF on the Table 1 trajectory"
  duration: 6.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [pid, afc, tdcivf]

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
  velocity_limit: 10.0              # rad/s, overspeed trip (the runs peak at 0.62)
  encoder_counts_per_rev: 1048576

trajectory:
  kind: quintic
  points: [0.0, 0.1, -0.1, 0.1, -0.1, 0.1, -0.1, 0.0, 0.0]   # Table 1, rad
  segment_duration: 0.75                                      # s (assumed: the time row is lost)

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
  tdcivf:
    mbar: 0.1
    gamma: 50.0
    omega_d: 10.0
    zeta: 1.0

sweep:
  figure: "Fig. 12a, 12b"
  controllers: [pid, afc, tdcivf]
