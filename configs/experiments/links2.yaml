# 2 independent axes: joint i is the chapter's single link (paper_s4.yaml's plant) with its
# inertia, mass, spring and friction scaled by s_i, and every joint's gains scaled with it (PID's K,
# TDCIVF's Mbar), so each joint's closed loop is the chapter's own; one drive node per joint (nodes
# 1-2), the F/T sensor at the last link's tip. The bench of issue 17: what an axis costs.
#   s = [1.0, 1.0]
#
#   tdc-hil run -e configs/experiments/links2.yaml -c tdcivf --mode lockstep
experiment:
  name: links2
  description: "2 independent chapter arms, one drive node each, the Table 1 quintic on every joint"
  duration: 6.0
  rate_hz: 1000
  seed: 1
  task: motion
  controllers: [pid, afc, tdcivf]

plant:
  kind: links
  links:
    - {inertia: 1, mass: 8.163, spring: 10, viscous: 10, coulomb: 20, length: 0.35, gravity: 9.8, substep_hz: 10000}   # joint 1: s = 1.0
    - {inertia: 1, mass: 8.163, spring: 10, viscous: 10, coulomb: 20, length: 0.35, gravity: 9.8, substep_hz: 10000}   # joint 2: s = 1.0

drive:
  node_id: 1                    # joints 1..n are drive nodes 1..n
  torque_limit: 300.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0
  encoder_counts_per_rev: 1048576

trajectory:                     # Table 1 on every joint
  kind: quintic
  points: [0.0, 0.1, -0.1, 0.1, -0.1, 0.1, -0.1, 0.0, 0.0]
  segment_duration: 0.75

controllers:
  pid:
    k: [1000, 1000]
    td: 0.05
    ti: 0.2
  afc:
    k: [1000, 1000]
    td: 0.05
    ti: 0.2
    eta: 0.001
    alpha: 0.7
    degree: 1
  tdcivf:
    mbar: [0.1, 0.1]
    gamma: 50.0
    omega_d: 10.0
    zeta: 1.0
