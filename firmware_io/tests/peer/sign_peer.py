"""Independent signer: pymavlink sends signed, unsigned, wrongly signed and replayed heartbeats to
our link, then verifies the signatures of what our link sends back.

Usage: sign_peer.py --udp PORT --key HEX64 --wrong-key HEX64 --report FILE
Good heartbeats carry PX4 OFFBOARD, unsigned ones MANUAL, wrongly signed ones ACRO.
"""
import argparse
import json
import os
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402


class Out:
    def __init__(self, sock, peer):
        self.sock, self.peer, self.last = sock, peer, b""

    def write(self, b):
        self.last = bytes(b)
        self.sock.sendto(b, self.peer)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--udp", type=int, required=True)
    ap.add_argument("--key", required=True)
    ap.add_argument("--wrong-key", required=True)
    ap.add_argument("--report", required=True)
    a = ap.parse_args()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.05)
    out = Out(sock, ("127.0.0.1", a.udp))

    def make(key):
        m = mavlink.MAVLink(out, srcSystem=1, srcComponent=1)
        if key is not None:
            m.signing.secret_key = bytes.fromhex(key)
            m.signing.link_id = 5
            m.signing.sign_outgoing = True
            m.signing.timestamp = int((time.time() - 1420070400) * 100000)
        return m

    good, bad, plain = make(a.key), make(a.wrong_key), make(None)

    def hb(m, main_mode):
        m.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                         mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main_mode << 16, mavlink.MAV_STATE_STANDBY)
        time.sleep(0.01)

    for _ in range(5):
        hb(good, 6)
    replay = out.last
    for _ in range(5):
        hb(plain, 1)
        hb(bad, 5)
    sock.sendto(replay, out.peer)
    for _ in range(5):
        hb(good, 6)

    # Verify what our link sends back, with the right key and unsigned frames refused.
    rx = mavlink.MAVLink(None, srcSystem=255, srcComponent=0)
    rx.robust_parsing = True
    rx.signing.secret_key = bytes.fromhex(a.key)
    rx.signing.allow_unsigned_callback = lambda _m, _id: False
    got, bad_data = 0, 0
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        try:
            data = sock.recv(65536)
        except socket.timeout:
            continue
        for m in rx.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                bad_data += 1
            else:
                got += 1
    report = {"received_ok": got, "bad_data": bad_data, "goodsig": rx.signing.goodsig_count,
              "badsig": rx.signing.badsig_count, "rejected_unsigned": rx.signing.reject_count}
    with open(a.report, "w") as f:
        json.dump(report, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
