#!/usr/bin/env bash
# Seeds fuzz/corpus/<target>/ from the project's fixtures, configs and scenarios, from
# ../shared/data (tlog, ulog, maps, bench) where present, and from small synthetic inputs
# written here. fuzz/corpus is gitignored: the seeds are derived, never committed (the few tiny
# hand-made ones live in fuzz/seeds/ and are copied in too). The UAV-Flow data (uavflow/) is
# never used.
#
# Usage: fuzz/make-corpus.sh            (idempotent; existing corpus files are kept)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
data="$root/../shared/data"
out="$root/fuzz/corpus"
mkdir -p "$out"
if [ ! -d "$data" ]; then
    echo "make-corpus: $data absent; seeding from fixtures/, configs/, scenarios/ only"
fi
python3 - "$root" "$data" "$out" <<'PY'
import hashlib, os, struct, sys, glob
root, data, out = sys.argv[1:4]

def put(target, blob, tag):
    d = os.path.join(out, target)
    os.makedirs(d, exist_ok=True)
    name = f"{tag}-{hashlib.sha1(blob).hexdigest()[:12]}"
    p = os.path.join(d, name)
    if not os.path.exists(p):
        with open(p, "wb") as f:
            f.write(blob)

def files(*patterns):
    seen = set()
    for pat in patterns:
        for p in sorted(glob.glob(pat)):
            if "uavflow" in p:
                continue  # never: UAV-Flow data stays out of the repository and the corpora
            h = hashlib.sha1(open(p, "rb").read()).hexdigest()
            if h not in seen:
                seen.add(h)
                yield p

# --- tlog records (8-byte big-endian us timestamp + one MAVLink frame) ---
def frame_len(b, i):
    if i >= len(b):
        return None
    if b[i] == 0xFD and i + 3 <= len(b):
        return 12 + b[i + 1] + (13 if b[i + 2] & 1 else 0)
    if b[i] == 0xFE and i + 2 <= len(b):
        return 8 + b[i + 1]
    return None

def tlog_records(b):
    i, recs = 0, []
    while i + 8 < len(b):
        n = frame_len(b, i + 8)
        if n is None or i + 8 + n > len(b):
            i += 1
            continue
        recs.append((i, b[i:i + 8 + n]))
        i += 8 + n
    return recs

for p in files(f"{root}/fixtures/*.tlog", f"{data}/tlog/*.tlog"):
    b = open(p, "rb").read()
    recs = tlog_records(b)
    base = os.path.basename(p).split(".")[0][:24]
    by_id = {}
    for off, r in recs:
        f = r[8:]
        mid = f[7] | (f[8] << 8) | (f[9] << 16) if f[0] == 0xFD else f[5]
        by_id.setdefault(mid, []).append(r)
    for mid, rs in sorted(by_id.items()):
        # mavlink_ingest: the first byte picks the chunk size, then raw frames of one id
        put("mavlink_ingest", bytes([0x40]) + b"".join(r[8:] for r in rs[:3]), f"{base}-id{mid}")
        put("tlog", b"".join(rs[:3]), f"{base}-id{mid}")
    # mixed slices: a few consecutive records from several places
    for k in range(0, len(recs), max(1, len(recs) // 12)):
        blob = b"".join(r for _, r in recs[k:k + 20])
        put("tlog", blob, f"{base}-slice{k}")
        put("mavlink_ingest", bytes([7]) + b"".join(r[8:] for _, r in recs[k:k + 20]), f"{base}-slice{k}")

# --- ULog: truncated real logs (keep_partial path) and small synthetic complete logs ---
for p in files(f"{root}/fixtures/*.ulg", f"{data}/ulog/*.ulg"):
    b = open(p, "rb").read()
    base = os.path.basename(p).split(".")[0][:24]
    put("ulog", b[:8192], f"{base}-head8k")

def ulog_msg(t, payload):
    return struct.pack("<HB", len(payload), ord(t)) + payload

def synthetic_ulog(n_samples, with_extras):
    hdr = b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 1_000_000)
    flags = ulog_msg("B", bytes(8) + bytes(8) + bytes(24))
    fmts = [
        "vehicle_local_position:uint64_t timestamp;float x;float y;float z;float vx;float vy;"
        "float vz;float ax;float ay;float az;float heading;bool xy_valid;bool z_valid;"
        "bool v_xy_valid;bool v_z_valid;",
        "vehicle_attitude:uint64_t timestamp;float[4] q;",
        "vehicle_status:uint64_t timestamp;uint8_t nav_state;",
    ]
    body = flags
    body += ulog_msg("I", bytes([len("char[4] sys_name")]) + b"char[4] sys_name" + b"SITL")
    for f in fmts:
        body += ulog_msg("F", f.encode())
    if with_extras:
        body += ulog_msg("P", bytes([len("float MPC_XY_VEL_MAX")]) + b"float MPC_XY_VEL_MAX" + struct.pack("<f", 12.0))
    for mid, name in enumerate(["vehicle_local_position", "vehicle_attitude", "vehicle_status"]):
        body += ulog_msg("A", bytes([0]) + struct.pack("<H", mid) + name.encode())
    for k in range(n_samples):
        t = 1_000_000 + 10_000 * k
        lp = struct.pack("<Q10f4B", t, k * 0.1, -k * 0.05, -1.0 - k * 0.01, 0.5, 0.1, 0.0, 0, 0, 0, 0.3, 1, 1, 1, 1)
        body += ulog_msg("D", struct.pack("<H", 0) + lp)
        body += ulog_msg("D", struct.pack("<H", 1) + struct.pack("<Q4f", t, 1.0, 0.0, 0.0, 0.0))
        if k % 3 == 0:
            body += ulog_msg("D", struct.pack("<H", 2) + struct.pack("<QB", t, 14 if k else 2))
        if with_extras and k == 1:
            body += ulog_msg("L", bytes([0x36]) + struct.pack("<Q", t) + b"takeoff detected")
            body += ulog_msg("O", struct.pack("<H", 25))
            body += ulog_msg("S", bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12]))
    return hdr + body

for n, extras in [(0, False), (1, False), (4, True), (12, True)]:
    put("ulog", synthetic_ulog(n, extras), f"synthetic-{n}")

# --- OctoMap .bt: truncated real map (header + first nodes) and tiny synthetic trees ---
def bt(size, res, body):
    return (b"# Octomap OcTree binary file\nid OcTree\nsize %d\nres %s\ndata\n" % (size, res.encode())) + body

put("octomap", bt(1, "0.1", b"\x00\x00"), "empty-root")
put("octomap", bt(9, "0.1", struct.pack("<H", 0xAAAA)), "root-8-occupied")
put("octomap", bt(9, "0.08", struct.pack("<H", 0x5555)), "root-8-free")
put("octomap", bt(10, "0.5", struct.pack("<H", 0x0003) + struct.pack("<H", 0xAAAA)), "two-levels")
put("octomap", bt(0, "0.1", b""), "size-0")
for p in files(f"{root}/fixtures/*.bt", f"{data}/maps/*.bt"):
    b = open(p, "rb").read()
    put("octomap", b[:4096], "real-head4k")
    put("octomap", b[:512], "real-head512")

# --- text formats: whole files ---
for p in files(f"{root}/configs/*.toml"):
    put("config", open(p, "rb").read(), os.path.basename(p).split(".")[0])
for p in files(f"{root}/scenarios/*.toml"):
    put("scenario", open(p, "rb").read(), os.path.basename(p).split(".")[0][:24])
for p in files(f"{root}/fixtures/forest.json", f"{data}/bench/*.json"):
    put("forest_json", open(p, "rb").read(), os.path.basename(p).split(".")[0])

# --- number streams: polyline and model outputs (see fuzz/src/lib.rs for the encoding) ---
def f64raw(v):
    return bytes([255]) + struct.pack("<d", v)
def f32raw(v):
    return bytes([255]) + struct.pack("<f", v)

def polyline_seed(n, step, conf, pose_tags=b""):
    b = bytes([n, 2]) + f64raw(1.5) + f64raw(60.0) + f64raw(60.0)
    b += f64raw(0.0) + f64raw(0.0) + f64raw(2.0) + bytes([0]) + struct.pack("<Q", 123)
    for k in range(n):
        b += f64raw(k * step) + f64raw(0.0) + f64raw(2.0) + f32raw(conf)
    return b + pose_tags

put("polyline", polyline_seed(10, 0.3, 0.9), "line10")
put("polyline", polyline_seed(81, 0.2, 0.7), "line81")
put("polyline", polyline_seed(3, 5.0, 0.5), "bigstep")
put("polyline", bytes([4, 2]) + bytes([0, 1, 2, 3, 4, 5, 6, 7]) * 8, "specials")

def model_seed(frames, window, stride, conf):
    b = bytes([frames, window, stride]) + f32raw(0.3)
    b += f64raw(0.0) + f64raw(0.0) + f64raw(2.0) + f64raw(1.0) + f64raw(0.0) + f64raw(0.0) + f64raw(0.0)
    starts = list(range(0, frames - window + 1, stride))
    if starts and starts[-1] != frames - window:
        starts.append(frames - window)
    for _ in starts:
        for _ in range(window - 1):
            b += f32raw(0.1) + f32raw(0.0) + f32raw(0.0) + f32raw(0.0) + f32raw(0.0) + f32raw(0.01)
        for _ in range(window - 1):
            b += f32raw(conf)
    return b

put("model_outputs", model_seed(9, 5, 2, 0.9), "clip9")
put("model_outputs", model_seed(33, 16, 8, 0.6), "clip33")
put("model_outputs", model_seed(12, 4, 3, 0.1), "lowconf")

# udp_peer: mode byte (0 none, 1 signing required, 2 optional), then operations (low 3 bits:
# 0/1 autopilot frame, 2 raw bytes, 3 cut frame, 4 bad CRC, 5 replay, 6 forged / wrong key,
# 7 time step; high nibble picks the attacker). See firmware_io/tests/peer_rule/mod.rs.
for mode in range(3):
    put("udp_peer", bytes([mode, 0, 1, 1, 2, 0x12, 9, 0xFD, 0xFF, 0, 0, 0, 1, 1, 0, 0, 0, 1, 3]), f"partial{mode}")
    put("udp_peer", bytes([mode, 0, 1, 0x25, 0, 1, 2, 0x36, 0, 0, 0x46, 1, 1, 7, 60, 0x16, 0, 1]), f"replay{mode}")
    put("udp_peer", bytes([mode, 0x16, 0, 0, 0, 4, 7, 80, 0x26, 1, 1, 0, 3, 0x34, 7, 3, 0x44, 5]), f"forge{mode}")
PY
if [ -d "$root/fuzz/seeds" ]; then
    for d in "$root"/fuzz/seeds/*/; do
        [ -d "$d" ] || continue
        t="$(basename "$d")"
        mkdir -p "$out/$t"
        cp -n "$d"* "$out/$t/" 2>/dev/null || true
    done
fi
for d in "$out"/*/; do
    printf 'make-corpus: %-15s %4d files %8d bytes\n' "$(basename "$d")" \
        "$(find "$d" -type f | wc -l)" "$(cat "$d"* | wc -c)"
done
