"""Reads a colonav run log with the reference Python `mcap` reader (PyPI).

Prints one line `<topic> <schema> <count>` per channel and checks that every
message decodes as JSON and that images have the size their header says.
Exit status 1 on any problem.
"""
import base64
import json
import sys
from collections import Counter

from mcap.reader import make_reader


def main(path: str) -> int:
    counts = Counter()
    schemas = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            print("no summary section: the file was not finished", file=sys.stderr)
            return 1
        for ch in summary.channels.values():
            schemas[ch.topic] = summary.schemas[ch.schema_id].name
            json.loads(summary.schemas[ch.schema_id].data)
        for schema, channel, message in reader.iter_messages():
            msg = json.loads(message.data)
            counts[channel.topic] += 1
            if schema.name == "foxglove.RawImage":
                data = base64.b64decode(msg["data"])
                if len(data) != msg["step"] * msg["height"]:
                    print(f"{channel.topic}: {len(data)} bytes for step {msg['step']} x height {msg['height']}", file=sys.stderr)
                    return 1
    for topic, schema in sorted(schemas.items()):
        print(f"{topic} {schema} {counts[topic]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
