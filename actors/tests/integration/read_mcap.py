"""Reads a colonav run log with the reference Python `mcap` reader (PyPI).

Prints one line `<topic> <schema> <count>` per channel, then
`indexed yes|no` (whether the file has its summary section: an unfinished
file, left by a crash, is read linearly), `updates <n1> <n2> ...` (the
update numbers of /metrics/update, in order) and, for /colon/scene,
`scene <lines> <centerline points> <max |coordinate| in m>` and, for
/camera/rgb, `rgb <frames> <smallest lit fraction> <distinct frames>` (lit:
a pixel whose brightest channel exceeds 8 of 255). Checks that
every message decodes as JSON and that images have the size their header
says. Exit status 1 on any problem; with `--require-index`, also when the
file has no summary.
"""
import base64
import json
import sys
from collections import Counter

from mcap.reader import make_reader


def main(path: str, require_index: bool) -> int:
    counts = Counter()
    schemas = {}
    updates = []
    scene = None
    rgb_lit, rgb_frames = [], set()
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None and require_index:
            print("no summary section: the file was not finished", file=sys.stderr)
            return 1
        if summary is not None:
            for ch in summary.channels.values():
                schemas[ch.topic] = summary.schemas[ch.schema_id].name
                json.loads(summary.schemas[ch.schema_id].data)
        for schema, channel, message in reader.iter_messages():
            msg = json.loads(message.data)
            schemas[channel.topic] = schema.name
            counts[channel.topic] += 1
            if schema.name == "foxglove.RawImage":
                data = base64.b64decode(msg["data"])
                if len(data) != msg["step"] * msg["height"]:
                    print(f"{channel.topic}: {len(data)} bytes for step {msg['step']} x height {msg['height']}", file=sys.stderr)
                    return 1
                if channel.topic == "/camera/rgb":
                    px = [max(data[i:i + 3]) for i in range(0, len(data), 3)]
                    rgb_lit.append(sum(v > 8 for v in px) / len(px))
                    rgb_frames.add(data)
            if channel.topic == "/metrics/update":
                updates.append(msg["it"]["updates"])
            if schema.name == "foxglove.SceneUpdate":
                lines = msg["entities"][0]["lines"]
                coords = [abs(p[k]) for line in lines for p in line["points"] for k in "xyz"]
                scene = (len(lines), len(lines[0]["points"]), max(coords))
    for topic, schema in sorted(schemas.items()):
        print(f"{topic} {schema} {counts[topic]}")
    print("indexed", "yes" if summary is not None else "no")
    print("updates", *updates)
    if scene is not None:
        print("scene", *scene)
    if rgb_lit:
        print("rgb", len(rgb_lit), min(rgb_lit), len(rgb_frames))
    return 0


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    sys.exit(main(args[0], "--require-index" in sys.argv))
