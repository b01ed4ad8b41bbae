"""Independent peer: pymavlink playing the PX4 side of the OFFBOARD protocol.

Usage: px4_peer.py --udp PORT | --dev PATH  --report FILE [--timeout S] [--takeover-after S]

Sends HEARTBEAT (PX4 custom_mode) at 5 Hz and LOCAL_POSITION_NED, ATTITUDE_QUATERNION,
EXTENDED_SYS_STATE, SYS_STATUS at 20 Hz with the fixed values in SENT. Accepts DO_SET_MODE(1, 6)
only after more than 1 s of SET_POSITION_TARGET_LOCAL_NED (else TEMPORARILY_REJECTED), arms only in
OFFBOARD, lands on NAV_LAND (AUTO.LAND, then disarms), then writes a JSON report and exits.
With --takeover-after S, a "pilot" switches to POSCTL after S s armed in OFFBOARD; the report then
counts the setpoints that still arrive more than 0.5 s after the takeover.
"""
import argparse
import json
import math
import os
import socket
import sys
import termios
import time
import tty

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

SENT = {
    "local_position_ned": [1.5, -2.5, -3.25, 0.5, -0.25, 0.125],
    "attitude_quaternion": [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4), 0.1, 0.2, 0.3],
    "voltage_mv": 15800,
    "current_ca": 1234,
    "remaining_pct": 77,
}


class Udp:
    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.peer = ("127.0.0.1", port)

    def write(self, b):
        try:
            self.sock.sendto(b, self.peer)
        except OSError:
            pass

    def read(self):
        try:
            return self.sock.recv(65536)
        except (BlockingIOError, OSError):
            return b""


class Dev:
    def __init__(self, path):
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        attrs = termios.tcgetattr(self.fd)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self.fd, termios.TCSANOW, attrs)

    def write(self, b):
        try:
            os.write(self.fd, b)
        except BlockingIOError:
            pass

    def read(self):
        try:
            return os.read(self.fd, 4096)
        except (BlockingIOError, OSError):
            return b""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--udp", type=int)
    ap.add_argument("--dev")
    ap.add_argument("--report", required=True)
    ap.add_argument("--timeout", type=float, default=25.0)
    ap.add_argument("--takeover-after", type=float)
    a = ap.parse_args()
    link = Udp(a.udp) if a.udp else Dev(a.dev)
    mav = mavlink.MAVLink(link, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True

    t0 = time.monotonic()
    main_mode, sub_mode, armed = 4, 3, False  # AUTO.LOITER, disarmed
    first_sp = last_sp_t = None
    n_sp = 0
    last_sp = None
    rejected = 0
    mode_accept_after_s = None
    commands = []
    hb = {"n": 0}
    land_t = None
    next_hb = next_tel = 0.0
    done_t = None
    active_t = takeover_t = None
    sp_after_takeover = 0

    while True:
        now = time.monotonic()
        t = now - t0
        if t > a.timeout:
            break
        if done_t is not None and now > done_t:
            break
        if now >= next_hb:
            next_hb = now + 0.2
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                               (main_mode << 16) | (sub_mode << 24),
                               mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY)
        if now >= next_tel:
            next_tel = now + 0.05
            ms = int(t * 1000)
            lp = SENT["local_position_ned"]
            mav.local_position_ned_send(ms, *lp)
            q = SENT["attitude_quaternion"]
            mav.attitude_quaternion_send(ms, *q)
            landed = mavlink.MAV_LANDED_STATE_IN_AIR if armed else mavlink.MAV_LANDED_STATE_ON_GROUND
            mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_MC, landed)
            mav.sys_status_send(0, 0, 0, 100, SENT["voltage_mv"], SENT["current_ca"], SENT["remaining_pct"], 0, 0, 0, 0, 0, 0)
        if armed and main_mode == 6 and active_t is None:
            active_t = now
        if a.takeover_after is not None and active_t is not None and takeover_t is None and now - active_t > a.takeover_after:
            main_mode, sub_mode = 3, 0  # pilot takes over: POSCTL
            takeover_t = now
            done_t = now + 1.5
        if land_t is not None and now - land_t > 0.6 and armed:
            armed = False
            main_mode, sub_mode = 4, 3
            done_t = now + 0.6
        data = link.read()
        if not data:
            time.sleep(0.002)
            continue
        for m in mav.parse_buffer(data) or []:
            typ = m.get_type()
            if typ == "SET_POSITION_TARGET_LOCAL_NED":
                if first_sp is None or (last_sp_t is not None and now - last_sp_t > 0.5):
                    first_sp = now
                last_sp_t = now
                n_sp += 1
                if takeover_t is not None and now - takeover_t > 0.5:
                    sp_after_takeover += 1
                last_sp = {k: getattr(m, k) for k in ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate",
                                                      "type_mask", "coordinate_frame", "target_system", "target_component")}
            elif typ == "HEARTBEAT":
                hb["n"] += 1
                hb.update(type=m.type, autopilot=m.autopilot, system_status=m.system_status,
                          srcSystem=m.get_srcSystem(), srcComponent=m.get_srcComponent())
            elif typ == "COMMAND_LONG":
                commands.append([m.command, m.param1, m.param2, m.confirmation])
                result = mavlink.MAV_RESULT_UNSUPPORTED
                if m.command == mavlink.MAV_CMD_DO_SET_MODE and int(m.param1) == 1 and int(m.param2) == 6:
                    streamed = (now - first_sp) if (first_sp is not None and now - last_sp_t < 0.5) else 0.0
                    if streamed > 1.0:
                        main_mode, sub_mode = 6, 0
                        result = mavlink.MAV_RESULT_ACCEPTED
                        if mode_accept_after_s is None:
                            mode_accept_after_s = streamed
                    else:
                        rejected += 1
                        result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                elif m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and int(m.param1) == 1:
                    if main_mode == 6:
                        armed = True
                        result = mavlink.MAV_RESULT_ACCEPTED
                    else:
                        result = mavlink.MAV_RESULT_DENIED
                elif m.command == mavlink.MAV_CMD_NAV_LAND:
                    main_mode, sub_mode = 4, 6
                    land_t = now
                    result = mavlink.MAV_RESULT_ACCEPTED
                mav.command_ack_send(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())

    report = {
        "setpoints": n_sp, "last_setpoint": last_sp, "rejected_mode_requests": rejected,
        "mode_accept_after_s": mode_accept_after_s, "commands": commands, "heartbeat": hb,
        "landed": land_t is not None and not armed, "takeover": takeover_t is not None,
        "setpoints_after_takeover": sp_after_takeover, "sent": SENT, "elapsed_s": time.monotonic() - t0,
    }
    with open(a.report, "w") as f:
        json.dump(report, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
