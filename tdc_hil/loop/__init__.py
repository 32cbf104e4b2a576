"""The 1 kHz path: the controller's loop against its drives, once per tick read -> update -> write.

``clock`` (now, sleep until), ``replies`` (seq matching, what completes a tick, frame counters),
``bringup`` (handshake, clock check, enable, disable), ``controller`` (the tick loop), ``result``
(the run's typed result), ``bench`` (where the drive runs: embedded, spawned, external) and
``session`` (``tdc-hil run``: laws in turn, one log each). Import rule: ``loop`` may import
``config``, ``wire``, ``laws``, ``host``, ``logs`` and ``firmware_sim``; only ``study`` and ``cli``
import ``loop``.
"""
