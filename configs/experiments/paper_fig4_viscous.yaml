# Reproduces Fig. 4 (a) and (d) of Jin, Kang & Chang (2008), section 3: IFBIC's tracking error on
# the single arm with Coulomb friction fixed at C_c = 20 Nm and viscous friction C_v = 0, 5, 10,
# 15 Nms/rad. The chapter's claim: viscous friction (a soft nonlinearity, cancelled by TDE) has
# little effect on the error. Plant, target impedance and eq. (33) reference as paper_s3.yaml
# (Mbar = 0.1 kg m^2, the assumption that file explains).
#
#   tdc-hil sweep configs/experiments/paper_fig4_viscous.yaml
experiment:
  name: paper_fig4_viscous
  description: "Fig. 4a, 4d: IFBIC with C_c = 20 Nm and C_v = 0, 5, 10, 15 Nms/rad, eq. (33) trajectory"
  duration: 10.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [ifbic]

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
  figure: "Fig. 4a, 4d"
  parameter: plant.viscous
  values: [0, 5, 10, 15]
  controllers: [ifbic]
