"""The SDO server of a node (CiA 301 7.2.4): expedited and segmented upload and download, abort.

One transfer at a time, as CiA 301 allows per SDO channel. An expedited download is checked and
written at once; a segmented one collects its segments (the toggle bit must alternate, starting at 0)
and writes the whole value when the segment with ``c`` = 1 arrives, so a value is never half
written. An upload of up to 4 bytes is expedited, a longer one (the device name 0x1008) segmented.
Every failure is answered with an abort frame naming the entry and the CiA 301 abort code; an abort
from the client ends the transfer without an answer.
"""

from __future__ import annotations

from dataclasses import dataclass

from tdc_hil.errors import CodecError
from tdc_hil.wire.canopen import sdo
from tdc_hil.wire.canopen.sdo import AbortCode, SdoAbort

from .dictionary import LiveDictionary


@dataclass
class _Transfer:
    upload: bool
    index: int
    subindex: int
    toggle: int = 0
    data: bytes = b""      # upload: what is left to send; download: what has arrived
    size: int | None = None


class SdoServer:
    """Answers the requests of one SDO channel from the node's :class:`LiveDictionary`."""

    def __init__(self, dictionary: LiveDictionary) -> None:
        self.od = dictionary
        self._transfer: _Transfer | None = None
        self.requests = 0
        self.aborts_sent = 0

    def reset(self) -> None:
        """Forget a transfer in progress (NMT reset, or the channel became unavailable)."""
        self._transfer = None

    def handle(self, data: bytes) -> bytes | None:
        """The response to one request frame (None: nothing to answer)."""
        self.requests += 1
        index, subindex = sdo.multiplexer(data)
        try:
            request = sdo.decode_request(data)
        except CodecError:
            self._transfer = None
            return self._abort(index, subindex, AbortCode.COMMAND_SPECIFIER_INVALID)
        if isinstance(request, sdo.Abort):
            self._transfer = None
            return None
        try:
            response = self._serve(request)
        except SdoAbort as exc:
            transfer = self._transfer
            if transfer is not None:
                index, subindex = transfer.index, transfer.subindex
            elif isinstance(request, (sdo.InitiateDownload, sdo.InitiateUpload)):
                index, subindex = request.index, request.subindex
            self._transfer = None
            return self._abort(index, subindex, exc.code)
        return sdo.encode_response(response)

    def _abort(self, index: int, subindex: int, code: AbortCode) -> bytes:
        self.aborts_sent += 1
        return sdo.encode_response(sdo.Abort(index, subindex, int(code)))

    def _serve(self, request: sdo.Request) -> sdo.Response:
        if isinstance(request, sdo.InitiateUpload):
            self._transfer = None
            value = self.od.read(request.index, request.subindex)
            if 1 <= len(value) <= sdo.EXPEDITED_DATA:
                return sdo.UploadResponse(request.index, request.subindex, value, len(value), True)
            self._transfer = _Transfer(True, request.index, request.subindex, 0, value, len(value))
            return sdo.UploadResponse(request.index, request.subindex, b"", len(value), False)
        if isinstance(request, sdo.InitiateDownload):
            self._transfer = None
            if request.expedited:
                self.od.write(request.index, request.subindex, request.data)
                return sdo.DownloadResponse(request.index, request.subindex)
            self.od.check_writable(request.index, request.subindex)
            self._transfer = _Transfer(False, request.index, request.subindex, 0, b"", request.size)
            return sdo.DownloadResponse(request.index, request.subindex)
        transfer = self._transfer
        if isinstance(request, sdo.UploadSegmentRequest):
            if transfer is None or not transfer.upload:
                raise SdoAbort(AbortCode.COMMAND_SPECIFIER_INVALID, "no upload in progress")
            if request.toggle != transfer.toggle:
                raise SdoAbort(AbortCode.TOGGLE_BIT_NOT_ALTERNATED)
            chunk, transfer.data = transfer.data[:sdo.SEGMENT_DATA], transfer.data[sdo.SEGMENT_DATA:]
            last = not transfer.data
            response = sdo.UploadSegment(transfer.toggle, chunk, last)
            transfer.toggle ^= 1
            if last:
                self._transfer = None
            return response
        assert isinstance(request, sdo.DownloadSegment)
        if transfer is None or transfer.upload:
            raise SdoAbort(AbortCode.COMMAND_SPECIFIER_INVALID, "no download in progress")
        if request.toggle != transfer.toggle:
            raise SdoAbort(AbortCode.TOGGLE_BIT_NOT_ALTERNATED)
        transfer.data += request.data
        response_toggle = transfer.toggle
        transfer.toggle ^= 1
        if transfer.size is not None and len(transfer.data) > transfer.size:
            raise SdoAbort(AbortCode.LENGTH_MISMATCH, f"{len(transfer.data)} bytes, {transfer.size} announced")
        if request.last:
            if transfer.size is not None and len(transfer.data) != transfer.size:
                raise SdoAbort(AbortCode.LENGTH_MISMATCH, f"{len(transfer.data)} bytes, {transfer.size} announced")
            self.od.write(transfer.index, transfer.subindex, transfer.data)
            self._transfer = None
        return sdo.DownloadSegmentResponse(response_toggle)
