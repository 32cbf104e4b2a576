# Section 3 of Jin, Kang & Chang (2008): simulation of a single arm with soft and hard
# nonlinearities (Figs. 3-7). Eq. (33) reference, target impedance Md = 1, Kd = 100, Bd = 20.
#
# Assumption the chapter forces: section 3 does not give Mbar. We use Mbar = 0.1 kg m^2, the value
# section 4 uses on the same arm; with it the chapter's claims hold (Figs. 4, 6, 7; see README).
experiment:
  name: paper_s3
  description: "Section 3: IFBIC and TDCIVF on the single arm, eq. (33) trajectory"
  duration: 10.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [ifbic, tdcivf]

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
