"""SDO transfers with one node over the controller's link (CiA 301 7.2.4).

:class:`SdoClient` runs a :class:`~tdc_hil.wire.canopen.sdo_client.ClientTransfer` (expedited or
segmented, upload or download) against node ``n`` on COB-IDs 0x600 + n / 0x580 + n: it sends each
request and waits up to ``timeout`` for the answer; every other frame that arrives meanwhile is
handed on (to the profile's frame sorter, so heartbeats and EMCYs are not lost while configuring).
An abort (the server's, or the client's own for a response that does not fit) raises
:class:`~tdc_hil.wire.canopen.sdo_client.SdoAborted`; no answer in time sends the abort "SDO protocol
timed out" and raises :class:`SdoTimeout`.
"""

from __future__ import annotations

from tdc_hil.errors import BenchTimeout
from tdc_hil.loop.link import FrameHandler, Link
from tdc_hil.wire.canopen import datatypes, sdo
from tdc_hil.wire.canopen.cobid import Service, cob_id
from tdc_hil.wire.canopen.datatypes import DataType, Value
from tdc_hil.wire.canopen.sdo import AbortCode
from tdc_hil.wire.canopen.sdo_client import ClientTransfer, SdoAborted

__all__ = ["SdoAborted", "SdoClient", "SdoTimeout"]


class SdoTimeout(BenchTimeout):
    """A node did not answer an SDO request in time."""

    def __init__(self, node: int, index: int, subindex: int, timeout: float) -> None:
        super().__init__("no_drive", f"drive node {node}: no SDO answer for 0x{index:04X}:{subindex:02X} within "
                                     f"{timeout:g} s")
        self.node = node


class SdoClient:
    """The SDO channel to ``node``; frames that are not its answers go to ``other``."""

    def __init__(self, link: Link, node: int, timeout: float, other: FrameHandler) -> None:
        self.link = link
        self.node = node
        self.timeout = timeout
        self.other = other
        self.tx = cob_id(Service.SDO_RX, node)    # requests: client -> server
        self.rx = cob_id(Service.SDO_TX, node)    # responses: server -> client
        self.transfers = 0
        self._answer: bytes | None = None

    def _take(self, fid: int, data: bytes) -> bool:
        if fid == self.rx:
            self._answer = bytes(data)
            return True
        self.other(fid, data)
        return False

    def run(self, transfer: ClientTransfer, timeout: float | None = None) -> ClientTransfer:
        """Send the transfer's requests until it is done; its ``value`` holds what an upload read."""
        limit = self.timeout if timeout is None else timeout
        request: bytes | None = transfer.first()
        self.transfers += 1
        while request is not None:
            self._answer = None
            self.link.send(self.tx, request)
            self.link.receive_until(self.link.clock.now() + limit, self._take)
            if self._answer is None:
                self.link.send(self.tx, sdo.encode_request(sdo.Abort(transfer.index, transfer.subindex,
                                                                     int(AbortCode.TIMEOUT))))
                raise SdoTimeout(self.node, transfer.index, transfer.subindex, limit)
            try:
                request = transfer.response(self._answer)
            except SdoAborted as exc:
                if exc.frame is not None:
                    self.link.send(self.tx, exc.frame)
                raise
        return transfer

    def upload(self, index: int, subindex: int, timeout: float | None = None) -> bytes:
        return self.run(ClientTransfer(index, subindex), timeout).value

    def download(self, index: int, subindex: int, data: bytes) -> None:
        self.run(ClientTransfer(index, subindex, data))

    def read(self, index: int, subindex: int, data_type: DataType, timeout: float | None = None) -> Value:
        """The value of an entry. An expedited answer that does not say its size carries 4 bytes: a
        shorter type is its first bytes (CiA 301 7.2.4.3.3)."""
        data = self.upload(index, subindex, timeout)
        n = datatypes.size(data_type)
        if n is not None and len(data) == sdo.EXPEDITED_DATA and n < len(data):
            data = data[:n]
        return datatypes.decode(data_type, data)

    def write(self, index: int, subindex: int, data_type: DataType, value: Value) -> None:
        self.download(index, subindex, datatypes.encode(data_type, value))
