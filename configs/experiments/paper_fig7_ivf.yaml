# Reproduces Fig. 7 of Jin, Kang & Chang (2008), section 3: TDCIVF's control input split into the
# target dynamics injection torque (tick field injection_torque, Mbar u) and the ideal velocity
# feedback torque (ivf_torque, Mbar Gamma (thd_ideal - thd)), with C_v = 10 Nms/rad and C_c = 0
# (Figs. 7a, 7b) and C_c = 20 Nm (Figs. 7c, 7d). The chapter's claim: the IVF is almost idle with
# soft nonlinearities only and activates with Coulomb friction. Plant, target impedance (Gamma =
# 50 1/s) and eq. (33) reference as paper_s3.yaml.
#
#   tdc-hil sweep configs/experiments/paper_fig7_ivf.yaml
experiment:
  name: paper_fig7_ivf
  description: "Fig. 7: TDCIVF injection and IVF torque, C_v = 10 Nms/rad, C_c = 0 and 20 Nm"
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
  figure: "Fig. 7a-7d"
  parameter: plant.coulomb
  values: [0, 20]
  controllers: [tdcivf]
