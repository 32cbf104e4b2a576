# Reproduces Fig. 6 of Jin, Kang & Chang (2008), section 3: the effect of the IVF gain Gamma in
# TDCIVF, C_c = 20 Nm and C_v = 10 Nms/rad, Gamma = 0, 10, 20 (Fig. 6a) and 40, 80 (Fig. 6b) 1/s.
# The chapter's claim: the tracking error due to Coulomb friction falls as Gamma grows (Gamma = 0
# is IFBIC). "controller.gamma" is the --set shorthand: controllers.tdcivf.gamma for each case.
# Plant, target impedance and eq. (33) reference as paper_s3.yaml.
#
#   tdc-hil sweep configs/experiments/paper_fig6_gamma.yaml
experiment:
  name: paper_fig6_gamma
  description: "Fig. 6: TDCIVF with C_c = 20 Nm, C_v = 10 Nms/rad and Gamma = 0, 10, 20, 40, 80 1/s"
  duration: 10.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [tdcivf]

plant:
  inertia: 1.0         # I, kg m^2
  mass: 8.163          # m, kg
  length: 0.35         # l, m
  gravity: 9.8         # g, m/s^2
  spring: 10.0         # K_disturbance, Nm/rad
  viscous: 10.0        # C_v, Nms/rad
  coulomb: 20.0        # C_c, Nm
  substep_hz: 10000

drive:
  torque_limit: 300.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0              # rad/s, overspeed trip (the runs peak at 0.62)
  encoder_counts_per_rev: 1048576   # 2^20

trajectory:
  kind: eq33
  amplitude: 0.15      # A, rad
  period: 5.0          # p, s

controllers:
  ifbic:
    mbar: 0.1
    md: 1.0
    bd: 20.0
    kd: 100.0
  tdcivf:
    mbar: 0.1
    md: 1.0
    bd: 20.0
    kd: 100.0
    gamma: 50.0

sweep:
  figure: "Fig. 6a, 6b"
  parameter: controller.gamma
  values: [0, 10, 20, 40, 80]
  controllers: [tdcivf]
