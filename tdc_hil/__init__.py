"""tdc-hil: a hardware-in-the-loop style CAN-bus servo bench for friction-compensation control."""

__version__ = "0.1.0"
