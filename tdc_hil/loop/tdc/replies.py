"""Reply tracking for the ``tdc`` profile: every received frame sorted, the awaited ones matched to
the command in flight by seq, the rest counted.

A reply echoes the seq of the command it answers, so the tracker tells fresh replies from late ones
(an older seq), duplicates and replies "from the future" (a seq not yet sent: another master on the
bus). Frames that are not replies are heartbeats and fault frames (which update the drive's state),
commands from someone else, frames for other nodes, frames that fail their checks, and ids outside
the map; each is counted, none is acted on beyond that.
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

    def __init__(self, codec: Codec, nodes: list[int], sensor_node: int) -> None:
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

    def expect(self, seq: int) -> None:
        """A command with ``seq`` went out: its replies are the awaited ones from now on."""
        self._want_seq = seq
        self.reply = Reply()
        self.encoder = self.moment = None
        n = len(self.nodes)
        self._encoders = [None] * n
        self._missing = n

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

    def frames(self) -> dict[str, int]:
        return {k: int(self.counters[k]) for k in COUNTER_KEYS}
