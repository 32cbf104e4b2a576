"""The simulated servo drive: friction-arm plant, sensors, drive state machine and CAN node.

Import rule: ``firmware_sim`` may import ``errors``, ``config``, ``wire``, ``laws`` and ``host`` of
tdc_hil (the frame maps, the CANopen codec and the plant's own models it shares with the controller).
A drive knows nothing of the controller that commands it: not its loop, its logs, its studies or its
command line.
"""

from tdc_hil.host.native import install as _install_native

_install_native()   # the compiled hot path, when built and fresh, before any module of it loads
