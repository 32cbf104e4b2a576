"""CANopen (CiA 301) and its drive profile (CiA 402): the one place that knows CANopen bytes.

Shared by the simulated drive (the slave, :mod:`firmware_sim.cia402`) and a controller acting as
the master. Modules:

* :mod:`.cobid`     the pre-defined connection set: COB-IDs of NMT, SYNC, EMCY, PDOs, SDO, heartbeat
* :mod:`.nmt`       NMT module control commands and heartbeat/boot-up states
* :mod:`.sdo`       SDO frames (expedited, segmented, abort) and the abort codes
* :mod:`.emcy`      EMCY frames, the error codes chosen for the drive's faults, error register bits
* :mod:`.pdo`       PDO mapping entries, transmission types, packing mapped values
* :mod:`.cia402`    controlword commands, statusword patterns, states, modes of operation
* :mod:`.datatypes` CANopen data types and their bytes
* :mod:`.od`        the object dictionaries (drive axis, F/T sensor): entries, defaults, limits, PDO maps
* :mod:`.eds`       the EDS (CiA 306) generated from a dictionary

Import rule: like the rest of ``tdc_hil.wire``, nothing here imports ``loop``, ``logs`` or ``study``.
"""
