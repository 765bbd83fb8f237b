#!/usr/bin/env bash
# Checks Orchesis' exports with independent readers (called from .ci/run):
#   - the MCAP export read by the `mcap` Python package: schemas, channels, message counts, time
#     order, summary; every message validated against the JSON Schema embedded in the file;
#   - the BVH export read by `bvhio`: joint world positions equal ours (from the motion JSON export)
#     within 1e-6 of the take's extent (bvhio computes in float32), and a float64 FK of the BVH text
#     written in this script agrees within 1e-9 relative per point.
# Environment: CI_FORMATS_OUT (output dir, default a temp dir), CI_FORMATS_VENV (venv to create or
# reuse, default $TMPDIR/orchesis-ci-formats-venv), CI_FORMATS_FRAMES (default 600).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${CI_FORMATS_OUT:-$(mktemp -d)}"
venv="${CI_FORMATS_VENV:-${TMPDIR:-/tmp}/orchesis-ci-formats-venv}"
frames="${CI_FORMATS_FRAMES:-600}"

echo "ci-formats: exporting a synthetic take to $out"
(cd "$root" && cargo run --quiet -p formats --example ci_export -- "$out" "$frames")

if [[ ! -x "$venv/bin/python" ]]; then
    echo "ci-formats: creating venv $venv"
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check mcap jsonschema bvhio

"$venv/bin/python" - "$out" "$frames" <<'PY'
import base64, json, math, sys
from pathlib import Path

import bvhio
import jsonschema
from mcap.reader import make_reader

out, frames = Path(sys.argv[1]), int(sys.argv[2])
failures = []

# --- MCAP -------------------------------------------------------------------------------------
expected = {"/skeleton/transforms": "foxglove.FrameTransforms", "/skeleton/scene": "foxglove.SceneUpdate",
            "/cameras/transforms": "foxglove.FrameTransforms",
            "/cameras/front/calibration": "foxglove.CameraCalibration",
            "/cameras/side/calibration": "foxglove.CameraCalibration",
            "/cameras/front/image": "foxglove.CompressedImage",
            "/cameras/side/image": "foxglove.CompressedImage"}
per_frame = {"/skeleton/transforms", "/skeleton/scene"}
with open(out / "take.mcap", "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        failures.append("MCAP has no summary/statistics")
    validators, counts, last_time, n = {}, {}, -1, 0
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        if channel.topic not in expected:
            failures.append(f"unexpected topic {channel.topic}")
            continue
        if schema.name != expected[channel.topic] or schema.encoding != "jsonschema" or channel.message_encoding != "json":
            failures.append(f"{channel.topic}: schema {schema.name}/{schema.encoding}, encoding {channel.message_encoding}")
        if schema.id not in validators:
            s = json.loads(schema.data)
            cls = jsonschema.validators.validator_for(s)
            cls.check_schema(s)
            validators[schema.id] = cls(s)
        errors = list(validators[schema.id].iter_errors(json.loads(message.data)))
        if errors:
            failures.append(f"{channel.topic} message {n}: {errors[0].message}")
        if schema.name == "foxglove.CompressedImage":
            img = json.loads(message.data)
            if img["format"] != "png" or not base64.b64decode(img["data"]).startswith(b"\x89PNG\r\n\x1a\n"):
                failures.append(f"{channel.topic} message {n}: not a PNG")
        if message.log_time < last_time:
            failures.append(f"log time goes backwards at message {n}")
        last_time = message.log_time
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        n += 1
    for topic in expected:
        want = frames if topic in per_frame else (len(range(0, frames, 4)) if topic.endswith("/image") else 1)
        if counts.get(topic) != want:
            failures.append(f"{topic}: {counts.get(topic)} messages, expected {want}")
    if summary is not None and summary.statistics is not None and summary.statistics.message_count != n:
        failures.append(f"summary says {summary.statistics.message_count} messages, read {n}")
    chunks = {c.compression for c in summary.chunk_indexes} if summary else set()
    print(f"mcap: {n} messages validated against embedded schemas, topics {counts}, chunk compression {chunks}")
    if chunks != {"zstd"}:
        failures.append(f"chunk compression {chunks}, expected zstd")

# --- BVH --------------------------------------------------------------------------------------
# bvhio computes in float32 (PyGLM vec3/quat), so its absolute error grows with coordinate size: the
# check is relative to the take's extent (the largest distance of any joint from the origin). A second,
# float64 forward kinematics written here from the BVH text must agree to 1e-9 relative.
ours = json.loads((out / "take.json").read_text())
names = [j["name"] for j in ours["skeleton"]["joints"]]
mpu = ours["source"]["metres_per_unit"]
assert ours["source"]["axes"] == "y-up"
extent = max(math.hypot(*p) for fr in ours["frames"] for p in fr["positions"])

def to_world(p):
    # File frame (Y up, file units) to the Orchesis world (Z up, metres): (x, -z, y) · unit.
    return (p[0] * mpu, -p[2] * mpu, p[1] * mpu)

root = bvhio.readAsHierarchy(str(out / "take.bvh"))
layout = [j for j, _, _ in root.layout()]
worst_extent = worst_point = 0.0
for f in range(frames):
    root.loadPose(f)
    positions = ours["frames"][f]["positions"]
    for joint in layout:
        p = joint.PositionWorld
        mine = positions[names.index(joint.Name)]
        err = math.dist(to_world((p.x, p.y, p.z)), mine)
        worst_extent = max(worst_extent, err / extent)
        worst_point = max(worst_point, err / max(math.hypot(*mine), 0.01))
print(f"bvhio: {len(layout)} joints x {frames} frames; worst error {worst_extent:.3e} of the take's extent "
      f"({extent:.3f} m); per point (1 cm floor) {worst_point:.3e}")
if len(layout) != sum(1 for j in ours["skeleton"]["joints"] if not j["end_site"]):
    failures.append(f"bvhio sees {len(layout)} joints")
if worst_extent > 1e-6:
    failures.append(f"bvhio positions differ from ours by {worst_extent:.3e} of the extent (limit 1e-6)")

def rot(axis, deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return {"X": [[1, 0, 0], [0, c, -s], [0, s, c]], "Y": [[c, 0, s], [0, 1, 0], [-s, 0, c]], "Z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[axis]

def mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]

def apply(a, v):
    return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]

tokens = (out / "take.bvh").read_text().split()
i, stack, joints = 1, [], []  # after HIERARCHY; joints: (name, parent, offset, channels)
pending = None
while tokens[i] != "MOTION":
    t = tokens[i]
    if t in ("ROOT", "JOINT"):
        pending = (tokens[i + 1], stack[-1] if stack else None); i += 2
    elif t == "End":
        pending = (None, stack[-1]); i += 2
    elif t == "{":
        joints.append([pending[0], pending[1], None, []]); stack.append(len(joints) - 1); i += 1
    elif t == "}":
        stack.pop(); i += 1
    elif t == "OFFSET":
        joints[stack[-1]][2] = [float(x) for x in tokens[i + 1:i + 4]]; i += 4
    elif t == "CHANNELS":
        n = int(tokens[i + 1]); joints[stack[-1]][3] = tokens[i + 2:i + 2 + n]; i += 2 + n
    else:
        raise SystemExit(f"unexpected BVH token {t}")
nframes = int(tokens[i + 2]); i += 6
values = [float(x) for x in tokens[i:]]
nch = sum(len(j[3]) for j in joints)
assert nframes == frames and len(values) == nch * frames
worst64 = 0.0
for f in range(frames):
    row, k = values[f * nch:(f + 1) * nch], 0
    g_rot, g_pos = [], []
    for name, parent, offset, channels in joints:
        t, r = list(offset), [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
        for c in channels:
            v = row[k]; k += 1
            if c.endswith("rotation"):
                r = mul(r, rot(c[0], v))
            else:
                t["XYZ".index(c[0])] = v
        if parent is None:
            g_rot.append(r); g_pos.append(t)
        else:
            d = apply(g_rot[parent], t)
            g_rot.append(mul(g_rot[parent], r)); g_pos.append([g_pos[parent][a] + d[a] for a in range(3)])
    positions = ours["frames"][f]["positions"]
    named = [j for j in range(len(joints)) if joints[j][0] is not None]
    for j in named:
        mine = positions[names.index(joints[j][0])]
        worst64 = max(worst64, math.dist(to_world(g_pos[j]), mine) / max(math.hypot(*mine), 0.01))
print(f"float64 reference FK: worst per-point relative error {worst64:.3e}")
if worst64 > 1e-9:
    failures.append(f"float64 FK differs from ours by {worst64:.3e} relative (limit 1e-9)")

if failures:
    print("ci-formats FAILED:")
    for line in failures:
        print("  -", line)
    sys.exit(1)
print("ci-formats: OK")
PY
