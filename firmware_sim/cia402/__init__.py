"""The simulated drive as CiA 301/CiA 402 slaves: one CANopen node per axis plus the F/T sensor node.

* :mod:`.device`      :class:`Cia402Drive`: the nodes, the plant, the SYNC-driven drive cycle (DriveLoop's node)
* :mod:`.axis`        one drive axis: CiA 402 objects, torque demand, statusword, faults, watchdog
* :mod:`.ft_node`     the F/T sensor node: forces and moments in TPDOs, tare
* :mod:`.slave`       what every node shares: NMT slave, heartbeat, SDO, PDOs, SYNC consumer, EMCY
* :mod:`.power`       the CiA 402 power state machine (Event enum, TRANSITIONS table)
* :mod:`.pdo_engine`  PDO configuration by SDO, RPDOs in, TPDOs out
* :mod:`.sdo_server`  expedited and segmented SDO transfers
* :mod:`.dictionary`  the live values of an object dictionary and its SDO access rules

The bytes are :mod:`tdc_hil.wire.canopen`'s; the physics is :mod:`firmware_sim.plant` /
:mod:`firmware_sim.planar_arm` / :mod:`firmware_sim.sensors`, shared with the tdc profile.
"""

from .device import Cia402Drive

__all__ = ["Cia402Drive"]
