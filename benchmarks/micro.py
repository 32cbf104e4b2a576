"""In-process costs: each law's step(), the plant, the codec, the embedded link, and the logger's share of a tick."""

from __future__ import annotations

import math
import os
import tempfile
import time
from typing import Any

from tdc_hil.config.experiment import PlantConfig
from tdc_hil.config.files import load_experiment
from tdc_hil.laws import LAWS, ControlLaw, Measurement, make_law
from tdc_hil.wire.frames import Codec


def _per_call_us(fn, n: int, repeat: int = 5) -> dict[str, float]:  # type: ignore[no-untyped-def]
    best, total = math.inf, 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n)
        dt = (time.perf_counter() - t0) / n
        best, total = min(best, dt), total + dt
    return {"best": round(best * 1e6, 3), "mean": round(total / repeat * 1e6, 3)}


# the laws the section 4 file has no settings for, and the file that has them
OTHER_EXPERIMENT = {"ifbic": "paper_s3", "lugre": "lugre_arm"}


def law_steps(experiment: str, n: int) -> dict[str, Any]:
    out = {}
    for name in LAWS:
        exp = load_experiment(experiment.replace("paper_s4", OTHER_EXPERIMENT.get(name, "paper_s4")), [], (name,))
        law = make_law(name, exp)
        samples = [Measurement(k * 1e-3, 0.1 * math.sin(k * 1e-3 * 6.0), 0.0) for k in range(n)]

        def run(count: int, law: ControlLaw = law, samples: list[Measurement] = samples) -> None:
            law.reset()
            step = law.step
            for m in samples[:count]:
                step(m)

        out[name] = _per_call_us(run, n)
    return out


def plant_advance(experiment: str, n: int) -> dict[str, float]:
    from firmware_sim.plant import FrictionArm

    plant = load_experiment(experiment).plant
    assert isinstance(plant, PlantConfig)
    arm = FrictionArm(plant)

    def run(count: int) -> None:
        for k in range(count):
            arm.advance(20.0 * math.sin(k * 0.006), 1e-3)

    return _per_call_us(run, n)


def codec_costs(n: int) -> dict[str, dict[str, float]]:
    c = Codec()
    fid_cmd, cmd = c.torque_command(1, 7, 12.5, 1)
    fid_enc, enc = c.encoder(1, 7, 123456, 1)
    fid_ft, ft = c.ft_force(16, 7, 1.0, 2.0, 3.0)

    def encode_command(count: int) -> None:
        for k in range(count):
            c.torque_command(1, k & 0xFFFF, 12.5, 1)

    def encode_encoder(count: int) -> None:
        for k in range(count):
            c.encoder(1, k & 0xFFFF, 123456, 1)

    def encode_ft(count: int) -> None:
        for k in range(count):
            c.ft_force(16, k & 0xFFFF, 1.0, 2.0, 3.0)

    def decode(fid: int, data: bytes):  # type: ignore[no-untyped-def]
        def run(count: int) -> None:
            for _ in range(count):
                c.decode(fid, data)
        return run

    return {"encode_torque_cmd": _per_call_us(encode_command, n), "encode_encoder": _per_call_us(encode_encoder, n),
            "encode_ft_force": _per_call_us(encode_ft, n), "decode_torque_cmd": _per_call_us(decode(fid_cmd, cmd), n),
            "decode_encoder": _per_call_us(decode(fid_enc, enc), n), "decode_ft_force": _per_call_us(decode(fid_ft, ft), n)}


def embedded_link(n: int) -> dict[str, float]:
    """One frame through the embedded bench's in-process link: send on one port, recv on the other
    (each with one listener, as in a run)."""
    from tdc_hil.wire.embedded import embedded_channel, open_embedded

    channel = embedded_channel()
    a, b = open_embedded(channel), open_embedded(channel)
    for port in (a, b):
        port.listeners.append(lambda ts, fid, data, tx: None)
    data = bytes(8)

    def run(count: int) -> None:
        send, recv = a.send, b.recv
        for _ in range(count):
            send(0x201, data)
            recv(0.0)

    try:
        return _per_call_us(run, n)
    finally:
        a.close()
        b.close()


def logging_cost(n: int, fields: int = 20) -> dict[str, Any]:
    """The logger's cost inside the loop per tick (4 frames + 1 tick handed to the writer), and the writer's."""
    from tdc_hil.host.procfs import cpu_seconds as process_cpu_seconds
    from tdc_hil.logs.writer import McapSink

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.mcap")
        sink = McapSink(path, [f"f{i}" for i in range(fields)], {"fields": "[]"})
        row = tuple(float(i) for i in range(fields))
        w0 = process_cpu_seconds(sink.proc.pid) or 0.0
        c0 = time.process_time()
        for k in range(n):
            for fid in (0x201, 0x181, 0x290, 0x310):
                sink(k * 1e-3, fid, b"\x01\x02\x03\x04\x05\x06\x07\x08", fid == 0x201)
            sink.tick(row)
        loop_cpu = time.process_time() - c0
        w1 = process_cpu_seconds(sink.proc.pid) or 0.0
        sink.close()
        size = os.path.getsize(path)
    return {"loop_us_per_tick": round(loop_cpu / n * 1e6, 3), "writer_us_per_tick": round((w1 - w0) / n * 1e6, 3),
            "bytes_per_tick": round(size / n, 1), "ticks": n}


def live_cost(n: int, fields: int = 20) -> dict[str, Any]:
    """The live view's cost inside the loop per tick (4 frames + 1 tick to the live process, every tick
    taken as in realtime), and the live process's own per tick it published, with no client (a
    client's share is in the interleaved realtime pairs). Not available without foxglove-sdk."""
    import importlib.util

    if importlib.util.find_spec("foxglove") is None:
        return {"available": False}
    from tdc_hil.host.procfs import cpu_seconds as process_cpu_seconds
    from tdc_hil.logs.live.feed import LiveFeed

    names = ["tick", "t", *(f"f{i}" for i in range(fields - 2))]
    feed = LiveFeed.start("127.0.0.1", 0, linger=0.0)
    feed.begin(names, {"controller": "bench", "mode": "realtime"}, "realtime")
    row = tuple(float(i) for i in range(fields))
    w0 = process_cpu_seconds(feed.proc.pid) or 0.0
    c0 = time.process_time()
    for k in range(n):
        for fid in (0x201, 0x181, 0x290, 0x310):
            feed(k * 1e-3, fid, b"\x01\x02\x03\x04\x05\x06\x07\x08", fid == 0x201)
        feed.tick(row)
    loop_cpu = time.process_time() - c0
    time.sleep(0.2)
    w1 = process_cpu_seconds(feed.proc.pid) or 0.0
    report = feed.close()
    published = report.get("ticks_published") or 0
    # handed over ~100x faster than 1 kHz, the live process takes what it can and the rest is dropped
    # at the pipe (as a stalled live view would): its cost is per tick it published
    return {"available": True, "loop_us_per_tick": round(loop_cpu / n * 1e6, 3),
            "live_process_us_per_tick": round((w1 - w0) / published * 1e6, 3) if published else None,
            "ticks": n, "ticks_dropped": report.get("ticks_dropped"), "published": published}
