"""pymavlink on the same work as firmware_io/benches/link.rs: decode the frames of the PX4 SITL
capture (timestamps stripped) and encode / encode+send SET_POSITION_TARGET_LOCAL_NED.

Usage: bench_pymavlink.py TLOG   -> one JSON line with frames/s and setpoints/s.
"""
import json
import math
import os
import socket
import struct
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402


def frames_of(path):
    data = open(path, "rb").read()
    out = bytearray()
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    pos = 0
    while pos + 8 < len(data):
        pos += 8
        stx = data[pos]
        if stx == 0xFD:
            n = 10 + data[pos + 1] + 2 + (13 if data[pos + 2] & 1 else 0)
        else:
            n = 6 + data[pos + 1] + 2
        out += data[pos:pos + n]
        pos += n
    return bytes(out)


def best(fn, reps=5):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        n = fn()
        ts.append(time.perf_counter() - t)
    return n, min(ts)


def main():
    stream = frames_of(sys.argv[1])

    def decode():
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        n = 0
        for i in range(0, len(stream), 4096):
            n += len(mav.parse_buffer(stream[i:i + 4096]) or [])
        return n

    frames, t_dec = best(decode)

    class Null:
        def write(self, b):
            pass

    def sp_args(i):
        t = i * 0.02
        return (i, 1, 1, 1, 2048, 3 * math.sin(t), 3 * math.cos(t), -3.0, 1.5 * math.cos(t), -1.5 * math.sin(t), 0.0,
                -0.75 * math.sin(t), -0.75 * math.cos(t), 0.0, math.pi / 2 - t, 0.0)

    def encode():
        mav = mavlink.MAVLink(Null(), srcSystem=1, srcComponent=191)
        for i in range(1000):
            mav.set_position_target_local_ned_send(*sp_args(i))
        return 1000

    n_enc, t_enc = best(encode)

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dst = sink.getsockname()

    class Udp:
        def write(self, b):
            out.sendto(b, dst)

    def encode_send():
        mav = mavlink.MAVLink(Udp(), srcSystem=1, srcComponent=191)
        for i in range(1000):
            mav.set_position_target_local_ned_send(*sp_args(i))
            try:
                while True:
                    sink.recv(2048)
            except BlockingIOError:
                pass
        return 1000

    n_es, t_es = best(encode_send)
    print(json.dumps({
        "decode_frames": frames, "decode_frames_per_s": frames / t_dec, "decode_bytes": len(stream),
        "encode_setpoints_per_s": n_enc / t_enc, "encode_send_udp_setpoints_per_s": n_es / t_es,
    }))


if __name__ == "__main__":
    main()
