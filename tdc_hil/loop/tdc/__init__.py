"""The ``tdc`` drive profile: the bench's own frame set (:mod:`tdc_hil.wire.frames`).

Each tick one TORQUE_CMD per axis with one seq; the tick is complete when every axis's ENCODER and
the F/T sensor's FT_FORCE echoing that seq are in (FT_TORQUE is logged, not awaited). Bring-up waits
for the drive's heartbeat, refuses a drive on the other clock, resets a fault and enables.
"""
