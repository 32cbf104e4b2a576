"""An SDO client transfer as a pure state machine: the requests to send and what each response means
(CiA 301 7.2.4.3: expedited and segmented upload and download, abort).

:class:`ClientTransfer` knows no bus and no clock: :meth:`ClientTransfer.first` is the request that
starts it, :meth:`ClientTransfer.response` takes each frame the server sends back and returns the
next request (None once the transfer is done). A value of up to 4 bytes is downloaded expedited, a
longer one in segments of 7 with the toggle bit; an upload is whatever the server chooses. The
server's abort, and a response that does not belong to the transfer (another multiplexer, a toggle
that did not alternate, another command specifier), end it with :class:`SdoAborted`; in the second
case its ``frame`` is the abort the client must send so that the server forgets the transfer too.
The master (:mod:`tdc_hil.loop.cia402.sdo`) runs it over the bus with a timeout.
"""

from __future__ import annotations

from tdc_hil.errors import CodecError, TdcHilError

from . import sdo
from .sdo import AbortCode


def abort_text(code: int) -> str:
    """``0x06020000 (object does not exist)``: the code and its CiA 301 meaning, for one-line errors."""
    try:
        meaning = AbortCode(code).name.lower().replace("_", " ")
    except ValueError:
        meaning = "unknown abort code"
    return f"0x{code:08X} ({meaning})"


class SdoAborted(TdcHilError):
    """The transfer of (index, subindex) ended with ``code``: aborted by the server (``frame`` None) or
    by this client, which must send ``frame`` to the server."""

    def __init__(self, index: int, subindex: int, code: int, frame: bytes | None = None, detail: str = "") -> None:
        who = "server" if frame is None else "client"
        super().__init__(f"0x{index:04X}:{subindex:02X}: SDO abort {abort_text(code)} by the {who}"
                         + (f": {detail}" if detail else ""))
        self.index = index
        self.subindex = subindex
        self.code = code
        self.frame = frame


class ClientTransfer:
    """One upload (``data`` None) or download of ``data`` to (index, subindex)."""

    def __init__(self, index: int, subindex: int, data: bytes | None = None) -> None:
        self.index = index
        self.subindex = subindex
        self.upload = data is None
        self._out = bytes(data or b"")        # download: what is left to send
        self._size: int | None = None         # upload: the size the server announced
        self.value = b""                      # upload: what has arrived
        self.done = False
        self._toggle = 0
        self._segmented = False
        self._initiated = False           # download: the initiate was answered

    def first(self) -> bytes:
        """The initiate request."""
        if self.upload:
            return sdo.encode_request(sdo.InitiateUpload(self.index, self.subindex))
        n = len(self._out)
        if 1 <= n <= sdo.EXPEDITED_DATA:
            return sdo.encode_request(sdo.InitiateDownload(self.index, self.subindex, self._out, n, True))
        self._segmented = True
        return sdo.encode_request(sdo.InitiateDownload(self.index, self.subindex, b"", n, False))

    def _fail(self, code: AbortCode, detail: str) -> SdoAborted:
        self.done = True
        frame = sdo.encode_request(sdo.Abort(self.index, self.subindex, int(code)))
        return SdoAborted(self.index, self.subindex, int(code), frame, detail)

    def response(self, data: bytes) -> bytes | None:
        """Take the server's response; the next request, or None when the transfer is complete."""
        if self.done:
            raise self._fail(AbortCode.COMMAND_SPECIFIER_INVALID, "a response after the transfer ended")
        try:
            answer = sdo.decode_response(data)
        except CodecError as exc:
            raise self._fail(AbortCode.COMMAND_SPECIFIER_INVALID, str(exc)) from exc
        if isinstance(answer, sdo.Abort):
            self.done = True
            raise SdoAborted(self.index, self.subindex, answer.code)
        if self.upload:
            return self._upload(answer)
        return self._download(answer)

    def _same_entry(self, index: int, subindex: int) -> None:
        if (index, subindex) != (self.index, self.subindex):
            raise self._fail(AbortCode.GENERAL_ERROR, f"response for 0x{index:04X}:{subindex:02X}")

    def _upload(self, answer: sdo.Response) -> bytes | None:
        if not self._segmented:
            if not isinstance(answer, sdo.UploadResponse):
                raise self._fail(AbortCode.COMMAND_SPECIFIER_INVALID, f"{type(answer).__name__} to an upload")
            self._same_entry(answer.index, answer.subindex)
            if answer.expedited:
                self.value = answer.data
                self.done = True
                return None
            self._segmented = True
            self._size = answer.size
            return sdo.encode_request(sdo.UploadSegmentRequest(self._toggle))
        if not isinstance(answer, sdo.UploadSegment):
            raise self._fail(AbortCode.COMMAND_SPECIFIER_INVALID, f"{type(answer).__name__} in a segmented upload")
        if answer.toggle != self._toggle:
            raise self._fail(AbortCode.TOGGLE_BIT_NOT_ALTERNATED, "upload segment")
        self.value += answer.data
        if self._size is not None and len(self.value) > self._size:
            raise self._fail(AbortCode.LENGTH_MISMATCH, f"{len(self.value)} bytes, {self._size} announced")
        if answer.last:
            if self._size is not None and len(self.value) != self._size:
                raise self._fail(AbortCode.LENGTH_MISMATCH, f"{len(self.value)} bytes, {self._size} announced")
            self.done = True
            return None
        self._toggle ^= 1
        return sdo.encode_request(sdo.UploadSegmentRequest(self._toggle))

    def _download(self, answer: sdo.Response) -> bytes | None:
        if not self._initiated:
            if not isinstance(answer, sdo.DownloadResponse):
                raise self._fail(AbortCode.COMMAND_SPECIFIER_INVALID, f"{type(answer).__name__} to a download")
            self._same_entry(answer.index, answer.subindex)
            self._initiated = True
            if not self._segmented:
                self.done = True
                return None
            return self._next_segment()
        if not isinstance(answer, sdo.DownloadSegmentResponse):
            raise self._fail(AbortCode.COMMAND_SPECIFIER_INVALID, f"{type(answer).__name__} in a segmented download")
        if answer.toggle != self._toggle:
            raise self._fail(AbortCode.TOGGLE_BIT_NOT_ALTERNATED, "download segment response")
        if not self._out:
            self.done = True
            return None
        self._toggle ^= 1
        return self._next_segment()

    def _next_segment(self) -> bytes:
        chunk, self._out = self._out[:sdo.SEGMENT_DATA], self._out[sdo.SEGMENT_DATA:]
        return sdo.encode_request(sdo.DownloadSegment(self._toggle, chunk, not self._out))
