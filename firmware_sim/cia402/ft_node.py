"""The F/T sensor as its own CANopen node: forces and moments in TPDO1 and TPDO2 on the drive's SYNC.

No standard device profile (0x1000 = 0): Fx, Fy, Fz in 0x2100 and Mx, My, Mz in 0x2101, INTEGER16 in
the tdc FT frames' units (0.02 N, 0.001 Nm), saturating at full scale like the sensor's ADC. The
reading is the drive's F/T model (:class:`firmware_sim.sensors.FtSensorModel`) after each step of the
plant, so the noise sequence is the tdc profile's. Writing the signature "tare" (0x65726174) to
0x2120 makes the present reading every axis's zero (another value: abort 0x08000020, as CiA 301 does
for a wrong 0x1010 signature).
"""

from __future__ import annotations

from collections.abc import Callable

from tdc_hil.wire.canopen.datatypes import Value
from tdc_hil.wire.canopen.od import FORCE_LSB, MOMENT_LSB, TARE_SIGNATURE, ft_sensor_dictionary
from tdc_hil.wire.canopen.sdo import AbortCode, SdoAbort

from .slave import Send, SlaveNode

INT16 = (-(1 << 15), (1 << 15) - 1)
Vector3 = tuple[float, float, float]


def _counts(value: float, lsb: float) -> int:
    return max(INT16[0], min(INT16[1], int(round(value / lsb))))


class FtSensorNode(SlaveNode):
    def __init__(self, node_id: int, send: Send, clock: Callable[[], float], sync_timeout: float,
                 heartbeat_ms: int, period: float) -> None:
        super().__init__(node_id, ft_sensor_dictionary(heartbeat_ms, period), send, clock, sync_timeout)
        self.reading: tuple[float, ...] = (0.0,) * 6
        self.zero: tuple[float, ...] = (0.0,) * 6
        self.od.add_validator(0x2120, 0, self._signature)
        self.od.on_write(0x2120, 0, lambda _: self._tare())

    @staticmethod
    def _signature(value: Value) -> None:
        if value != TARE_SIGNATURE:
            raise SdoAbort(AbortCode.CANNOT_STORE, "write 0x65726174 (\"tare\") to tare the sensor")

    def _tare(self) -> None:
        self.zero = self.reading
        self.od.set(0x2120, 0, 0)

    def update(self, force: Vector3, moment: Vector3) -> None:
        """A new reading (N, Nm, sensor frame) for the TPDOs of this SYNC."""
        self.reading = tuple(force) + tuple(moment)
        values = [r - z for r, z in zip(self.reading, self.zero)]
        for sub in (1, 2, 3):
            self.od.set(0x2100, sub, _counts(values[sub - 1], FORCE_LSB))
            self.od.set(0x2101, sub, _counts(values[sub + 2], MOMENT_LSB))

    def reset_application(self) -> None:
        super().reset_application()
        self.zero = (0.0,) * 6
