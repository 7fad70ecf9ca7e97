"""The controller's MAVLink wire code against pymavlink: frames read, and a tick's setpoints framed.

    python benchmarks/bench_wire.py [--frames N] [--vehicles N] [--smoke]

Reading: GLOBAL_POSITION_INT, ATTITUDE and HEARTBEAT frames (what a vehicle streams), one a
datagram, through ``FrameReader.parse`` and through pymavlink's ``parse_buffer``. Writing: one
tick's SET_ATTITUDE_TARGET for N vehicles on their own links, through ``send_attitudes``' path
(``attitude_target_payloads``, one record array, then ``frame_payload``) and through pymavlink's encode and pack. Prints
microseconds a frame both ways and their ratio (docs/speed.md); the frames are checked equal first.
Streamed: positions, attitudes and airspeeds as a UDP link reads them, one tuple each
(``FrameReader.streamed``), against ``FrameReader.parse``. Taking in: what the I/O thread does with each streamed frame after reading it, the same three
kinds (positions, attitudes, airspeeds) of one vehicle in turn through ``Vehicle.on_message``.
The read path: all of that for N vehicles on their own UDP links, in one thread (no GIL shared).
"""
from __future__ import annotations

import argparse
import math
import socket
import time
from typing import Any

import numpy as np

from mavformation.mav.links import Signing, _packed
from mavformation.mav.vehicle import Vehicle, attitude_target_payloads
from mavformation.mav.wire import SET_ATTITUDE_TARGET, frame_payload


def streamed_frames() -> list[bytes]:
    enc = Signing().encoder(sysid=7)
    msgs = [enc.global_position_int_encode(123456, 473977430, 85455940, 500000, 100000, 1500, -200, 10, 9000),
            enc.attitude_encode(123456, 0.3, 0.05, 1.2, 0.01, 0.02, 0.2),
            enc.heartbeat_encode(1, 3, 217, 15, 4, 3)]
    return [_packed(m, enc) for m in msgs]


def read_us(frames: list[bytes], rounds: int) -> tuple[float, float]:
    fast, plain = Signing().reader(), Signing().parser()
    assert [bytes(m.get_msgbuf()) for f in frames for m in fast.parse(f)] == \
        [bytes(m.get_msgbuf()) for f in frames for m in plain.parse_buffer(f) or []]
    t = time.perf_counter()
    for _ in range(rounds):
        for f in frames:
            fast.parse(f)
    ours = time.perf_counter() - t
    t = time.perf_counter()
    for _ in range(rounds):
        for f in frames:
            plain.parse_buffer(f)
    theirs = time.perf_counter() - t
    n = rounds * len(frames)
    return ours / n * 1e6, theirs / n * 1e6


def streamed_messages(enc: Any, boot_ms: int) -> tuple[Any, ...]:
    """What a vehicle streams, one of each, stamped ``boot_ms``: a position, an attitude, an airspeed."""
    return (enc.global_position_int_encode(boot_ms, 473977430, 85455940, 500000, 100000, 1500, -200, 10, 9000),
            enc.attitude_encode(boot_ms, 0.3, 0.05, 1.2, 0.01, 0.02, 0.2),
            enc.vfr_hud_encode(20.0, 21.0, 90, 50, 100.0, 0.1))


def read_streamed_us(rounds: int) -> tuple[float, float]:
    """Microseconds a frame: a position, an attitude and an airspeed (one datagram each) read as
    a UDP link reads them (``FrameReader.streamed``), and through ``FrameReader.parse``."""
    enc = Signing().encoder(sysid=7)
    frames = [_packed(m, enc) for m in streamed_messages(enc, 123456)]
    reader = Signing().reader()
    for f in frames:   # the same fields both ways
        light, (whole,) = reader.streamed(f), reader.parse(f)
        assert [getattr(light, name) for name in whole.fieldnames] == [getattr(whole, name) for name in whole.fieldnames]
    timings = []
    for read in (reader.streamed, reader.parse):
        t = time.perf_counter()
        for _ in range(rounds):
            for f in frames:
                read(f)
        timings.append((time.perf_counter() - t) / (rounds * len(frames)) * 1e6)
    return timings[0], timings[1]


def take_in_us(rounds: int) -> float:
    """Microseconds a message in ``Vehicle.on_message``: GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD,
    20 ms apart, each newer than the last (the clock accepts every one)."""
    enc, reader = Signing().encoder(sysid=7), Signing().reader()
    enc.srcComponent = 1   # the autopilot's own: anything else is dropped unread
    msgs = []
    for k in range(rounds):
        boot_ms = 1000 + 20 * k
        for m in streamed_messages(enc, boot_ms):
            msgs.extend(reader.parse(_packed(m, enc)))
    vehicle = Vehicle(7, None)  # type: ignore[arg-type]  # taking in sends nothing
    t = time.perf_counter()
    for k, m in enumerate(msgs):
        vehicle.on_message(m, k * 0.0067, k * 0.0067)
    took = time.perf_counter() - t
    assert vehicle.clock.counts.accepted == 2 * rounds and vehicle.airspeed_mps == 20.0
    return took / len(msgs) * 1e6


def read_path_us(n: int, rounds: int) -> tuple[float, float]:
    """Microseconds a message through the I/O thread's whole path, in this one thread: ``n``
    vehicles on their own UDP links (real sockets), each with a position, an attitude and an
    airspeed waiting; ``Router._read`` on every link (recvfrom, reading, routing, the radio
    budget's count) into each ``Vehicle.on_message``. The fastest and the median round."""
    from mavformation.mav.clock import ControllerClock
    from mavformation.mav.links import Router, UdpLink

    vehicles_socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        vehicles_socks.append(s)
    links = {f"udpout:127.0.0.1:{s.getsockname()[1]}": s for s in vehicles_socks}
    opened = {spec: UdpLink(spec, Signing()) for spec in links}
    assign = {k + 1: spec for k, spec in enumerate(opened)}
    clock, vehicles = ControllerClock(), dict[int, Vehicle]()

    def dispatch(msg: object, wall_s: float, sysid: int) -> None:   # as the controller's
        vehicles[sysid].on_message(msg, clock.at_wall_s(wall_s), wall_s)
    router = Router(dict(opened), assign, dispatch)
    encoders = []
    for sysid, spec in assign.items():
        vehicles[sysid] = Vehicle(sysid, router)
        enc = Signing().encoder(sysid=sysid)
        enc.srcComponent = 1
        encoders.append((enc, links[spec], opened[spec].sock.getsockname()))
    per_round = []
    try:
        for r in range(rounds):
            boot_ms = 1000 + 20 * r
            for enc, sock, to in encoders:
                for m in streamed_messages(enc, boot_ms):
                    sock.sendto(_packed(m, enc), to)
            time.sleep(0.01)   # all of it in the links' buffers
            t = time.perf_counter()
            for spec in opened:
                router._read(spec)
            per_round.append((time.perf_counter() - t) / (3 * n) * 1e6)
    finally:
        for s in vehicles_socks:
            s.close()
        for link in opened.values():
            link.close()
    assert all(v.clock.counts.accepted == 2 * rounds and v.airspeed_mps == 20.0 for v in vehicles.values())
    return min(per_round), float(np.median(per_round))


def tick(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return rng.uniform(-0.6, 0.6, n), rng.uniform(-0.2, 0.2, n), rng.uniform(0.3, 0.7, n)


def ours_frames(encoders: list, roll: np.ndarray, pitch: np.ndarray, thrust: np.ndarray) -> list[bytes]:
    rows = attitude_target_payloads(list(range(1, len(encoders) + 1)), [7] * len(encoders), roll, pitch, thrust, 1000)
    return [frame_payload(enc, SET_ATTITUDE_TARGET, row) for enc, row in zip(encoders, rows)]


def theirs_frames(encoders: list, roll: np.ndarray, pitch: np.ndarray, thrust: np.ndarray) -> list[bytes]:
    out = []
    for k, enc in enumerate(encoders):
        r, p = float(roll[k]) / 2, float(pitch[k]) / 2
        q = [math.cos(r) * math.cos(p), math.sin(r) * math.cos(p), math.cos(r) * math.sin(p), -math.sin(r) * math.sin(p)]
        out.append(_packed(enc.set_attitude_target_encode(1000, k + 1, 1, 7, q, 0.0, 0.0, 0.0, float(thrust[k])), enc))
    return out


def write_us(n: int, ticks: int) -> tuple[float, float]:
    rng = np.random.default_rng(1)
    sample = tick(n, rng)
    # the same bytes both ways (numpy's and math's sin/cos may differ in the last bit; not on these)
    assert ours_frames([Signing().encoder() for _ in range(n)], *sample) == \
        theirs_frames([Signing().encoder() for _ in range(n)], *sample)
    timings = []
    for build in (ours_frames, theirs_frames):
        encoders = [Signing().encoder() for _ in range(n)]
        t = time.perf_counter()
        for _ in range(ticks):
            build(encoders, *sample)
        timings.append((time.perf_counter() - t) / (ticks * n) * 1e6)
    return timings[0], timings[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60_000, help="frames read each way")
    ap.add_argument("--vehicles", type=int, default=250, help="setpoints a tick")
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--smoke", action="store_true", help="a few hundred frames: that it runs (CI)")
    args = ap.parse_args()
    frames, ticks = (300, 3) if args.smoke else (args.frames, args.ticks)
    ours, theirs = read_us(streamed_frames(), max(1, frames // 3))
    print(f"read:  FrameReader {ours:.2f} us a frame, pymavlink {theirs:.2f} us: {theirs / ours:.1f}x")
    light, whole = read_streamed_us(max(1, frames // 3))
    print(f"read streamed: FrameReader.streamed {light:.2f} us a frame, FrameReader.parse {whole:.2f} us: "
          f"{whole / light:.1f}x")
    print(f"take in: Vehicle.on_message {take_in_us(max(1, frames // 3)):.2f} us a message")
    fastest, median = read_path_us(args.vehicles, 3 if args.smoke else 30)
    print(f"read path: {args.vehicles} links, Router._read into Vehicle.on_message, {median:.2f} us a message "
          f"(median round; fastest {fastest:.2f})")
    ours, theirs = write_us(args.vehicles, ticks)
    print(f"write: {args.vehicles} setpoints a tick, {ours:.2f} us a frame, pymavlink {theirs:.2f} us: "
          f"{theirs / ours:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
