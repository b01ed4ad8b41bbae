"""Oracle: per-message-id counts of a QGC tlog as pymavlink reads it.

Usage: tlog_counts.py FILE [DIALECT]   (DIALECT defaults to "common")
Prints one JSON object: {"total": N, "bad": B, "counts": {"<msgid>": count, ...}}.
BAD_DATA frames are counted in "bad" only; unknown ids are counted by id.
"""
import json
import os
import sys

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = sys.argv[2] if len(sys.argv) > 2 else "common"
from pymavlink import mavutil  # noqa: E402


def main() -> None:
    log = mavutil.mavlink_connection(sys.argv[1], dialect=os.environ["MAVLINK_DIALECT"])
    counts = {}
    total = 0
    bad = 0
    while True:
        msg = log.recv_msg()
        if msg is None:
            break
        total += 1
        if msg.get_type() == "BAD_DATA":
            bad += 1
            continue
        name = msg.get_type()
        if name.startswith("UNKNOWN_"):
            key = name[len("UNKNOWN_"):]
        else:
            key = str(msg.get_msgId())
        counts[key] = counts.get(key, 0) + 1
    print(json.dumps({"total": total, "bad": bad, "counts": counts}, sort_keys=True))


if __name__ == "__main__":
    main()
