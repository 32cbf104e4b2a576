# Impedance control against the section 3 wall of Jin, Kang & Chang (2008) (theta_e = 0.2 rad,
# K_e = 12000 Nm/rad, B_e = 0.40 Nms/rad): IFBIC (eq. 25) against TDCIVF (eq. 18) with the
# interaction torque tau_s measured through the F/T frames (experiment.task: impedance), target
# impedance M_d = 1 kg m^2, B_d = 20 Nms/rad, K_d = 100 Nm/rad, the section 3 arm.
#
# The desired position goes beyond the wall: a rest-to-rest quintic from 0 to 0.3 rad over 1 s,
# then a hold at 0.3 rad. The quintic (rather than a step to a hold at 0.3 rad) shows the contact
# best: the arm meets the wall at 0.53 rad/s after a tracked approach (a step to a hold at 0.3 rad
# hits it at 0.71 rad/s after 0.23 s of untracked transient), so the impact is smaller (peak
# |tau_s| 56 Nm instead of 72 Nm) and the 2.4 s that follow show the settled contact. At rest in
# contact the target impedance (eq. 9) predicts tau_s = -K_d (theta_d - theta):
# theta = 0.2 + K_d 0.1 / (K_d + K_e) = 0.20083 rad, tau_s = -9.92 Nm.
#
# Swept: Coulomb friction C_c = 0 (soft nonlinearities only) and 20 Nm (section 3's hard
# nonlinearity), C_v = 10 Nms/rad. Not a figure of the chapter (its section 3 reference, eq. 33,
# never reaches the wall; its contact results are the human-robot cooperation of Figs. 8-10).
# What it shows: with C_c = 0 both laws settle on the prediction (-9.92 Nm, residual < 0.04 Nm).
# With C_c = 20 IFBIC sticks against the wall with a 0.25 Nm static error, while TDCIVF (Gamma =
# 50) does not settle: the IVF, an integral of the impedance error, and stiction make a stick-slip
# limit cycle at the wall (tau_s between 0 and -44 Nm at about 8 Hz, in contact a third of the
# time; its mean, -9.8 Nm, is still the prediction's). RMS of s (eq. 20) is TDCIVF's smaller at both.
#
#   tdc-hil sweep configs/experiments/paper_contact.yaml
experiment:
  name: paper_contact
  description: "Contact: IFBIC vs TDCIVF pushing into the section 3 wall (quintic 0 -> 0.3 rad in 1 s, then hold)"
  duration: 3.0
  rate_hz: 1000
  seed: 1
  task: impedance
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
  wall:
    position: 0.2      # theta_e, rad
    stiffness: 12000.0 # K_e, Nm/rad
    damping: 0.4       # B_e, Nms/rad

drive:
  torque_limit: 300.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0              # rad/s, overspeed trip (the runs peak at 0.62)
  encoder_counts_per_rev: 1048576   # 2^20

trajectory:
  kind: quintic
  points: [0.0, 0.3]   # rad: 0.1 rad beyond the wall
  segment_duration: 1.0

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
  figure: "contact"
  parameter: plant.coulomb
  values: [0, 20]
  controllers: [ifbic, tdcivf]
