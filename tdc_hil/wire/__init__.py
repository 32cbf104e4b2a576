"""What crosses the wire: the frame map (and its DBC), the ports to a bus, bus load.

``frames`` is the only module that knows bytes; ``ports`` the only door to python-can (and the
in-process link of the embedded bench). Import rule: ``wire`` imports ``errors``, ``config`` and
``host``; none of ``loop``, ``logs``, ``study`` or ``cli``.
"""
