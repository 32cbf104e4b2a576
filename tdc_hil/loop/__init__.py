"""The 1 kHz path: the controller's loop against its drives, once per tick read -> update -> write.

``clock`` (now, sleep until), ``link`` (a port, the clock, the embedded pump), ``profile`` (the
drive-profile protocol) with its two profiles ``tdc/`` (the bench's frames: seq matching, handshake,
enable) and ``cia402/`` (the CANopen CiA 402 master: SDO, configuration, NMT, the power state machine,
SYNC, TPDOs), ``measure``, ``controller`` (the tick loop), ``result``
(the run's typed result), ``bench`` (where the drive runs: embedded, spawned, external) and
``session`` (``tdc-hil run``: laws in turn, one log each). Import rule: ``loop`` may import
``errors``, ``config``, ``wire``, ``laws``, ``host``, ``logs``, ``firmware_sim`` and ``version``; only
``study``, ``api``, ``cli`` and the benchmarks import ``loop``.
"""
