# The chapter's single arm with LuGre friction instead of Karnopp's model (future work 3 of Jin,
# Kang & Chang 2008: compare TDCIVF, which uses no friction model, with LuGre model-based control).
# Plant, trajectory and the PID/AFC/TDCIVF gains are those of section 4 (paper_s4.yaml: Table 1,
# 8 quintic segments of 0.75 s); the friction is the LuGre model of Canudas de Wit, Olsson, Astrom &
# Lischinsky (1995) with the paper's Table I carried over to the arm (firmware_sim/friction.py,
# LuGre): the bristles' natural frequency sqrt(sigma0/I) = 316 rad/s and damping ratio 0.5 as in
# Table I, its forces times 20 (F_c = the chapter's C_c = 20 Nm, F_s = 1.5 F_c), hence its
# displacements and velocities times 20 (v_s = 0.02 rad/s); sigma2 = the chapter's C_v.
# The lugre law's model equals the plant's (its defaults); see lugre_compensation.yaml for the
# same laws with the model off by -30 % and +30 %.
#
#   tdc-hil run --experiment configs/experiments/lugre_arm.yaml --controller pid,afc,tdcivf,lugre
experiment:
  name: lugre_arm
  description: "The section 4 arm with LuGre friction: PID, PID + AFC, TDCIVF and PID + LuGre observer"
  duration: 6.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [pid, afc, tdcivf, lugre]

plant:
  inertia: 1.0
  mass: 8.163
  length: 0.35
  gravity: 9.8
  spring: 10.0
  viscous: 10.0                     # sigma_2, Nms/rad (the chapter's C_v)
  coulomb: 20.0                     # F_c, Nm (the chapter's C_c)
  stiction: 30.0                    # F_s, Nm (Table I: F_s = 1.5 F_c)
  stribeck_velocity: 0.02           # v_s, rad/s (Table I's 0.001 m/s times 20)
  friction: lugre
  lugre:
    sigma0: 1.0e5                   # Nm/rad: sqrt(sigma0 / I) = 316 rad/s, as Table I's sqrt(sigma0 / m)
    sigma1: 316.22776601683796      # Nms/rad: sqrt(sigma0 I), Table I's damping ratio 0.5
  substep_hz: 10000

drive:
  torque_limit: 300.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0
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
  lugre:                            # PID of eq. (38) with the same gains, plus the LuGre observer
    k: 1000.0
    td: 0.05
    ti: 0.2
    sigma0: 1.0e5
    sigma1: 316.22776601683796
    sigma2: 10.0
    coulomb: 20.0
    stiction: 30.0
    stribeck_velocity: 0.02
    model_scale: 1.0
    observer_gain: 0.05
    feedforward_inertia: 0.0
