"""The ``cia402`` drive profile: the controller as the CANopen master of CiA 402 drives in cyclic
synchronous torque (mode 10).

* :mod:`.sdo`       SDO transfers with one node over the link (the pure transfer is
                    :mod:`tdc_hil.wire.canopen.sdo_client`), aborts as one-line errors
* :mod:`.objects`   what the profile needs of a drive and what it writes, in order: the
                    configuration plan as data
* :mod:`.bringup`   find the nodes, check them, configure them, NMT start, walk the power state
                    machine to OPERATION ENABLED, the first SYNC; disable (quick stop, disable voltage)
* :mod:`.replies`   every received frame sorted: TPDOs matched to the SYNC they answer, EMCY,
                    heartbeats, the drive's state, frame counters
* :mod:`.profile`   :class:`Cia402Profile`, the :class:`~tdc_hil.loop.profile.DriveProfile` the loop runs

Only :mod:`tdc_hil.wire.canopen` knows CANopen bytes; this package knows the order of things.
"""
