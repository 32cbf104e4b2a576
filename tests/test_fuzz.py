"""Property and fuzz tests: decoders and the config loader raise only their own errors."""

from __future__ import annotations

import math
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tdc_hil.config.experiment import ConfigError
from tdc_hil.config.files import experiment_from_dict, load_experiment
from tdc_hil.errors import CodecError
from tdc_hil.wire.frames import (
    ID_TABLE,
    Codec,
    Control,
    DriveFault,
    DriveState,
    Encoder,
    FaultCode,
    FtForce,
    Heartbeat,
    NodeKind,
    TorqueCommand,
    crc8,
)

codec = Codec()
ids = st.one_of(st.sampled_from(sorted(ID_TABLE)), st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF))


@settings(max_examples=2000, deadline=None)
@given(ids, st.binary(min_size=0, max_size=12))
def test_decoder_raises_only_codec_errors(fid: int, data: bytes) -> None:
    try:
        value = codec.decode(fid, data)
    except CodecError:
        return
    assert len(data) == 8
    for v in value:
        assert not isinstance(v, float) or math.isfinite(v)


seqs = st.integers(0, 0xFFFF)


@settings(max_examples=500, deadline=None)
@given(st.integers(1, 15), seqs, st.floats(-20000, 20000, allow_nan=False), st.sampled_from(
    [Control.NONE, Control.ENABLE, Control.FAULT_RESET, Control.ENABLE | Control.FAULT_RESET]))
def test_torque_command_round_trip(node: int, seq: int, torque: float, control: int) -> None:
    got = codec.decode(*codec.torque_command(node, seq, torque, control))
    assert isinstance(got, TorqueCommand)
    assert (got.node, got.seq, got.control) == (node, seq, control)
    assert abs(got.torque - torque) <= 0.5e-5 + 1e-12 * abs(torque)


@settings(max_examples=500, deadline=None)
@given(st.integers(1, 15), seqs, st.integers(-(2**31), 2**31 - 1), st.integers(0, 2), st.integers(0, 0x3F))
def test_encoder_round_trip(node: int, seq: int, counts: int, state: int, flags: int) -> None:
    status = state | (flags << 2) & 0xFC
    got = codec.decode(*codec.encoder(node, seq, counts, status))
    assert isinstance(got, Encoder) and (got.node, got.seq, got.counts, got.status) == (node, seq, counts, status)


@settings(max_examples=500, deadline=None)
@given(st.integers(16, 31), seqs, *[st.floats(-655.36, 655.34, allow_nan=False)] * 3)
def test_ft_round_trip(node: int, seq: int, fx: float, fy: float, fz: float) -> None:
    got = codec.decode(*codec.ft_force(node, seq, fx, fy, fz))
    assert isinstance(got, FtForce) and got.seq == seq
    for a, b in zip((got.fx, got.fy, got.fz), (fx, fy, fz)):
        assert abs(a - b) <= 0.01 + 1e-9


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 15), st.sampled_from([c for c in FaultCode if c]), st.integers(0, 255), seqs,
       st.integers(-32768, 32767), st.integers(0, 255), st.integers(0, 2), st.sampled_from(list(NodeKind)),
       st.integers(0, 0xFFFF * 100 + 99))
def test_fault_and_heartbeat_round_trip(node, code, flags, seq, detail, counter, state, kind, uptime) -> None:  # type: ignore[no-untyped-def]
    fault = DriveFault(node, int(code), int(DriveState.FAULT), flags, seq, detail)
    assert codec.decode(*codec.fault(node, int(code), int(DriveState.FAULT), flags, seq, detail)) == fault
    hb = codec.decode(*codec.heartbeat(node, state, int(kind), counter, uptime))
    assert isinstance(hb, Heartbeat) and (hb.counter, hb.uptime_ms, hb.kind) == (counter, uptime // 100 * 100, kind)


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 15), st.integers(0, 255), st.integers(0, 255), st.binary(min_size=7, max_size=7))
def test_fault_and_heartbeat_frames_that_are_not_the_drives_never_decode(node, code, state, head) -> None:  # type: ignore[no-untyped-def]
    """Valid-CRC frames with an unknown fault code, a state other than FAULT, or a heartbeat that is
    not protocol 3 with a known kind and state: CodecError with a reason, never a value."""
    fid = 0x080 + node
    data = bytes([code, state]) + head[2:] + bytes([crc8(fid.to_bytes(2, "little") + bytes([code, state]) + head[2:])])
    try:
        value = codec.decode(fid, data)
    except CodecError as exc:
        assert exc.reason in ("crc", "content")
    else:
        assert value.code in {int(c) for c in FaultCode} and value.state == DriveState.FAULT


json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=10), children, max_size=4),
    max_leaves=20)
keys = st.sampled_from(["experiment", "plant", "drive", "trajectory", "controllers", "runtime", "sweep", "x"])
sub_keys = st.sampled_from(["inertia", "coulomb", "kind", "points", "tdcivf", "pid", "wall", "push", "rate_hz",
                            "duration", "faults", "ft_sensor", "gamma", "mbar", "omega_d", "zeta", "position_limits"])
documents = st.dictionaries(keys, st.one_of(json_like, st.dictionaries(sub_keys, json_like, max_size=5)), max_size=6)


@settings(max_examples=800, deadline=None)
@given(documents)
def test_config_loader_raises_only_config_errors(doc: dict) -> None:  # type: ignore[type-arg]
    try:
        experiment_from_dict(doc, "fuzz.yaml")
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.yaml")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(max_size=200))
def test_config_files_of_arbitrary_text(tmp_path: Path, text: str) -> None:
    p = tmp_path / "fuzz.yaml"
    p.write_text(text, encoding="utf-8")
    try:
        load_experiment(p)
    except ConfigError:
        pass


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(documents)
def test_config_files_of_arbitrary_yaml_documents(tmp_path: Path, doc: dict) -> None:  # type: ignore[type-arg]
    p = tmp_path / "fuzz.yaml"
    p.write_text(yaml.safe_dump(doc), encoding="utf-8")
    try:
        load_experiment(p, ["plant.coulomb=5"])
    except ConfigError:
        pass
