"""The simulated servo drive: friction-arm plant, sensors, drive state machine and CAN node."""
