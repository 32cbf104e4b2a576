# Section 6 of Jin, Kang & Chang (2008): human-robot cooperation on a 2-DOF SCARA-type arm
# (Figs. 8, 9, 10). The end effector draws a 0.1 m circle in 4 s in free space, stands still, and is
# pushed by a scripted "human" forth and back along Y (5-11 s), then with a steady 10 N (from 12 s).
# The push is applied by the drive's simulation at the tip; the controller sees it only through the
# F/T frames. Target impedance: M_xd = diag(20, 20) kg, K_xd = diag(2000, 500) N/m, zeta = 1 in free
# space and 6 in contact. Cartesian IFBIC against Cartesian TDCIVF (eqs. 58-65).
#
# Assumptions the chapter forces: it does not give the arm's parameters, the circle or the force
# profile; ours are stated below (a 0.4 m + 0.3 m SCARA with joint friction of 6 and 3 Nm).
experiment:
  name: paper_fig10_cooperation
  description: "Section 6: Cartesian IFBIC vs TDCIVF, circle then a person pushing along Y"
  duration: 24.0
  rate_hz: 1000
  seed: 1
  task: impedance
  controllers: [cartesian_ifbic, cartesian_tdcivf]
  command_limit: 150.0

plant:
  kind: planar2
  link_lengths: [0.4, 0.3]     # m
  masses: [8.0, 4.0]           # kg
  com: [0.2, 0.15]             # m, joint to centre of mass
  inertias: [0.11, 0.03]       # kg m^2 about the centre of mass
  gravity: 0.0                 # horizontal SCARA
  viscous: [4.0, 2.0]          # Nms/rad per joint
  coulomb: [6.0, 3.0]          # Nm per joint
  initial_position: [-0.115871, 1.845055]   # the circle's start point (0.35, 0.25) m, elbow up
  human:
    direction: [0.0, 1.0]      # along Y
    points: [[5.0, 0.0], [6.0, 10.0], [7.0, 10.0], [8.0, 0.0], [9.0, -10.0], [10.0, -10.0], [11.0, 0.0],
             [12.0, 0.0], [13.0, 10.0], [24.0, 10.0]]   # [s, N]

drive:
  node_id: 1                   # joints 1 and 2 are drive nodes 1 and 2
  torque_limit: 150.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0              # rad/s, overspeed trip (the circle and the push peak at 1.19)
  encoder_counts_per_rev: 1048576

trajectory:
  kind: circle
  center: [0.35, 0.35]         # m
  radius: 0.1                  # m
  duration: 4.0                # s, one revolution, rest to rest
  start_angle: -1.5707963267948966

controllers:
  cartesian_ifbic:
    mbar: [0.1, 0.05]
    mass: [20.0, 20.0]
    stiffness: [2000.0, 500.0]
    zeta_free: 1.0
    zeta_contact: 6.0
  cartesian_tdcivf:
    mbar: [0.1, 0.05]
    gamma: 50.0
    mass: [20.0, 20.0]
    stiffness: [2000.0, 500.0]
    zeta_free: 1.0
    zeta_contact: 6.0

sweep:
  controllers: [cartesian_ifbic, cartesian_tdcivf]
  figure: "Figs. 8, 9, 10"
