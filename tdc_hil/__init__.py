"""tdc-hil: a hardware-in-the-loop style CAN-bus servo bench for friction-compensation control."""

from tdc_hil.version import __version__

__all__ = ["__version__"]
