# The chapter's future work 3: TDCIVF (no friction model) against LuGre model-based friction
# compensation (PID + the observer of Canudas de Wit et al. 1995), and PID, on the arm with LuGre
# friction (lugre_arm.yaml: the section 4 arm, Table 1 trajectory), with the compensator's model
# exact (model_scale 1) and with every one of its six parameters 30 % low (0.7) or high (1.3).
#
#   tdc-hil sweep configs/experiments/lugre_compensation.yaml --out /tmp/repro --json
#
# controller.model_scale is the lugre law's own key; PID and TDCIVF, which have no model, run once
# each as reference cases (pid_reference, tdcivf_reference: their settings as below), drawn as
# horizontal lines against the model error.
experiment:
  name: lugre_compensation
  description: "LuGre arm: PID, TDCIVF and PID + LuGre observer, its model exact and 30 % off"
  duration: 6.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [pid, tdcivf, lugre]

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
    sigma0: 1.0e5                   # Nm/rad
    sigma1: 316.22776601683796      # Nms/rad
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
  tdcivf:
    mbar: 0.1
    gamma: 50.0
    omega_d: 10.0
    zeta: 1.0
  lugre:
    k: 1000.0
    td: 0.05
    ti: 0.2
    sigma0: 1.0e5
    sigma1: 316.22776601683796
    sigma2: 10.0
    coulomb: 20.0
    stiction: 30.0
    stribeck_velocity: 0.02
    observer_gain: 0.05             # 1/s: sigma0 k = 5000 Nm/(rad s), the PID's own K / T_I
    feedforward_inertia: 0.0

sweep:
  figure: "future work 3"
  parameter: controller.model_scale
  values: [0.7, 1.0, 1.3]
  controllers: [pid, tdcivf, lugre]
