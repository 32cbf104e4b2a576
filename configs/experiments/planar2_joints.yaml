# Joint-space TDCIVF on the 2-DOF SCARA arm of sections 5-6 (paper_fig10_cooperation.yaml's plant):
# each joint follows a Table 1 style quintic (+-0.3 rad about the arm's rest pose, 0.75 s segments),
# in free space. The arm's inertia seen by each joint differs by an order of magnitude (about
# 1.06 kg m^2 at the shoulder, 0.12 at the elbow, in this pose), so section 2.6's "the elements of
# Mbar can be tuned separately" has something to find:
#
#   tdc-hil tune configs/experiments/planar2_joints.yaml --controller tdcivf --out /tmp/repro
#
# The gains below are the chapter's section 4 values on both joints (Mbar scaled by the joints'
# inertia ratio on the elbow, as paper_fig10's Cartesian laws do).
experiment:
  name: planar2_joints
  description: "2-DOF SCARA, joint space: a quintic per joint, TDCIVF (and PID, AFC, IFBIC)"
  duration: 4.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [tdcivf]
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
  initial_position: [-0.115871, 1.845055]

drive:
  node_id: 1                   # joints 1 and 2 are drive nodes 1 and 2
  torque_limit: 150.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0
  encoder_counts_per_rev: 1048576

trajectory:
  kind: joints
  joints:
    - kind: quintic
      points: [-0.115871, 0.184129, -0.415871, 0.184129, -0.415871, -0.115871]
      segment_duration: 0.75
    - kind: quintic
      points: [1.845055, 1.545055, 2.145055, 1.545055, 2.145055, 1.845055]
      segment_duration: 0.75

controllers:
  pid:
    k: [1000.0, 200.0]
    td: 0.05
    ti: 0.2
  afc:
    k: [1000.0, 200.0]
    td: 0.05
    ti: 0.2
    eta: 0.001
    alpha: 0.7
  ifbic:
    mbar: [0.1, 0.01]
    omega_d: 10.0
    zeta: 1.0
  tdcivf:
    mbar: [0.1, 0.01]
    gamma: 50.0
    omega_d: 10.0
    zeta: 1.0
