"""Reply tracking for the ``tdc`` profile: every received frame sorted, the awaited ones matched to
the command in flight by seq, the rest counted.

A reply echoes the seq of the command it answers, so the tracker tells fresh replies from late ones
(an older seq), duplicates and replies "from the future" (a seq not yet sent: another master on the
bus). Frames that are not replies are heartbeats and fault frames (which update the drive's state),
commands from someone else, frames for other nodes, frames that fail their checks, and ids outside
the map; each is counted, none is acted on beyond that.

``use_late`` (``runtime.late_replies``): a late reply is still counted late, but once every frame
it needs is in (every encoder and the F/T force of one seq) and it is newer than the last sample
handed out, it stands in for the awaited reply when that one has not come by the end of the wait:
over a link with a latency of whole periods (:mod:`tdc_hil.wire.impairment`) the newest sample is
one that answers an older command, as on any bus a controller reads without waiting.
"""

from __future__ import annotations

from collections import Counter

from tdc_hil.errors import CodecError
from tdc_hil.loop.profile import Reply
from tdc_hil.wire.frames import (
    SATURATED,
    STATE_MASK,
    Codec,
    DriveFault,
    Encoder,
    FtForce,
    FtTorque,
    Function,
    Heartbeat,
    classify,
)

COUNTER_KEYS = ("replies", "late_replies", "duplicate_replies", "future_replies", "saturated_replies", "bad_frames",
                "unknown_frames", "foreign_frames", "foreign_commands", "heartbeats", "fault_frames")


class ReplyTracker:
    """The controller's view of its drive nodes (``nodes``, one per axis) and F/T sensor."""

    def __init__(self, codec: Codec, nodes: list[int], sensor_node: int, use_late: bool = False) -> None:
        self.codec = codec
        self.nodes = nodes
        self.sensor_node = sensor_node
        self.counters: Counter[str] = Counter()
        self.reply = Reply()
        # the drive's state as its frames say it
        self.drive_state: int | None = None
        self.drive_fault: DriveFault | None = None
        self.heartbeat_seen = False
        self.drive_lockstep: bool | None = None
        self.encoder: Encoder | None = None        # the last axis's encoder of a complete reply
        self.moment: FtTorque | None = None
        # the command in flight
        self._want_seq = -1
        self._encoders: list[Encoder | None] = [None] * len(nodes)
        self._missing = len(nodes)
        self._replied_seqs: set[int] = set()
        self._encoder_axis = {int(Function.ENCODER) + node: i for i, node in enumerate(nodes)}
        self._force_id = int(Function.FT_FORCE) + sensor_node
        self._reply_ids = {*self._encoder_axis, self._force_id, int(Function.FT_TORQUE) + sensor_node}
        # use_late: the replies to older commands still being assembled, the newest complete one, and
        # the seq of the newest sample handed out
        self.use_late = use_late
        self._late: dict[int, tuple[list[Encoder | None], tuple[float, float, float] | None]] = {}
        self._late_reply: Reply | None = None
        self._late_seq = -1
        self._used_seq: int | None = None

    def expect(self, seq: int) -> None:
        """A command with ``seq`` went out: its replies are the awaited ones from now on."""
        if self.use_late:  # the sample the last tick used
            if self.reply.positions is not None:
                self._used_seq = self._want_seq
            elif self._late_reply is not None:
                self._used_seq = self._late_seq
            self._late_reply = None
        self._want_seq = seq
        self.reply = Reply()
        self.encoder = self.moment = None
        n = len(self.nodes)
        self._encoders = [None] * n
        self._missing = n

    @property
    def sample(self) -> Reply:
        """The tick's measurement: the awaited reply, or (``use_late``) the newest late one instead
        when the awaited one's encoders did not all come."""
        if self._late_reply is not None and self.reply.positions is None:
            return self._late_reply
        return self.reply

    @property
    def complete(self) -> bool:
        """The reply a tick needs: every encoder and the F/T force (the moments frame is logged, not
        awaited: no law uses it)."""
        reply = self.reply
        return reply.positions is not None and reply.force is not None

    def take(self, fid: int, data: bytes) -> bool:
        """Sort one received frame; True once the awaited reply is complete."""
        entry = classify(fid)
        if entry is None:
            self.counters["unknown_frames"] += 1
            return False
        function, node = entry
        if fid not in self._reply_ids:
            mine = node in self.nodes or (node == self.sensor_node and function in (Function.FT_FORCE, Function.FT_TORQUE))
            if not mine:
                self.counters["foreign_frames"] += 1
                return False
        try:
            value = self.codec.decode(fid, data)
        except CodecError:
            self.counters["bad_frames"] += 1
            return False
        if fid in self._reply_ids:
            return self._take_reply(fid, function, value)  # type: ignore[arg-type]
        if function is Function.TORQUE_CMD:
            self.counters["foreign_commands"] += 1
        elif isinstance(value, Heartbeat):
            if value.node == self.nodes[-1]:
                self.heartbeat_seen = True
                self.drive_state = value.state
                self.drive_lockstep = value.lockstep
            self.counters["heartbeats"] += 1
        elif isinstance(value, DriveFault):
            self.counters["fault_frames"] += 1
            self.drive_fault = value
            self.drive_state = value.state
        return False

    def _take_reply(self, fid: int, function: Function, value: Encoder | FtForce | FtTorque) -> bool:
        """A reply frame: the one awaited, or late, duplicated or from the future."""
        seq = value.seq
        if seq == self._want_seq:
            axis = self._encoder_axis.get(fid)
            if axis is not None:
                assert isinstance(value, Encoder)
                if self._encoders[axis] is None:
                    self._take_encoder(value, axis)
                else:
                    self.counters["duplicate_replies"] += 1
            elif fid == self._force_id:
                assert isinstance(value, FtForce)
                if self.reply.force is None:
                    self.reply.force = (value.fx, value.fy, value.fz)
            elif self.moment is None:
                assert isinstance(value, FtTorque)
                self.moment = value
            return self.complete
        delta = (self._want_seq - seq) & 0xFFFF
        if 0 < delta < 0x8000:
            if function is Function.ENCODER:
                self.counters["late_replies" if seq not in self._replied_seqs else "duplicate_replies"] += 1
                self._replied_seqs.add(seq)
            if self.use_late:
                self._take_late(fid, seq, value)
        else:
            self.counters["future_replies"] += 1
        return False

    def _take_encoder(self, value: Encoder, axis: int) -> None:
        self._encoders[axis] = value
        self.drive_state = value.status & STATE_MASK
        if value.status & SATURATED:
            self.counters["saturated_replies"] += 1
        self._missing -= 1
        if self._missing == 0:
            self.encoder = value
            position = self.codec.position
            self.reply.positions = [position(e.counts) for e in self._encoders]  # type: ignore[union-attr]
            self._replied_seqs.add(value.seq)
            self.counters["replies"] += 1

    def _newer(self, seq: int, than: int | None) -> bool:
        return than is None or 0 < ((seq - than) & 0xFFFF) < 0x8000

    def _take_late(self, fid: int, seq: int, value: Encoder | FtForce | FtTorque) -> None:
        """Assemble a late reply; complete and newer than any sample handed out, it is the stand-in."""
        if not self._newer(seq, self._used_seq) or (self._late_reply is not None and not self._newer(seq, self._late_seq)):
            return
        encoders, force = self._late.get(seq) or ([None] * len(self.nodes), None)
        axis = self._encoder_axis.get(fid)
        if axis is not None:
            encoders[axis] = value  # type: ignore[assignment]
        elif fid == self._force_id:
            assert isinstance(value, FtForce)
            force = (value.fx, value.fy, value.fz)
        if force is None or any(e is None for e in encoders):
            self._late[seq] = (encoders, force)
            if len(self._late) > 64:  # the oldest never completed: its frames were lost
                del self._late[max(self._late, key=lambda s: (self._want_seq - s) & 0xFFFF)]
            return
        self._late.pop(seq, None)
        position = self.codec.position
        self._late_reply = Reply([position(e.counts) for e in encoders], force)  # type: ignore[union-attr]
        self._late_seq = seq

    def frames(self) -> dict[str, int]:
        return {k: int(self.counters[k]) for k in COUNTER_KEYS}
