# The single arm of sections 3 and 4, for `python -m firmware_sim --plant configs/plants/paper_arm.yaml`.
seed: 1
rate_hz: 1000
plant:
  inertia: 1.0
  mass: 8.163
  length: 0.35
  gravity: 9.8
  spring: 10.0
  viscous: 10.0
  coulomb: 20.0
drive:
  node_id: 1
  torque_limit: 300.0
  position_limits: [-3.0, 3.0]
  velocity_limit: 10.0              # rad/s, overspeed trip (the runs peak at 0.62)
  watchdog_periods: 100
