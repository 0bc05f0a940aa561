#!/usr/bin/env python3
"""Read a poco episode file with the standard Python `mcap` package, independently of poco.

Proves that the files poco-data writes are ordinary MCAP: the stock reader (with CRC checks on)
lists the channels and schemas, and plain `json` + `base64` + `struct` decode every message.

Usage:
    scripts/interop-venv.sh     # creates target/interop-venv (pinned mcap, zstandard, lz4)
    target/interop-venv/bin/python bench/mcap_interop.py FILE.mcap   # JSON report on stdout

The Rust test `crates/data/tests/python_interop.rs` runs this script with POCO_PYTHON, or else
with the venv of scripts/interop-venv.sh (it fails when neither works and skips only with
POCO_SKIP_INTEROP=1; docs/data.md, "Interop tests"), and compares the report with what poco's own reader returns: message counts, episode metadata, and the decoded
values of the first step (points, tactile image, markers, state, and the wrench where the file
has one), bit for bit.
"""

import base64
import json
import struct
import sys
from collections import Counter

from mcap.reader import make_reader


def f32_list(b64):
    raw = base64.b64decode(b64)
    if len(raw) % 4:
        raise ValueError("float32 payload length is not a multiple of 4")
    return list(struct.unpack("<%df" % (len(raw) // 4), raw))


def main(path):
    counts = Counter()
    schemas = {}
    episodes = []
    first = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        f.seek(0)
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] += 1
            schemas[topic] = {
                "schema": schema.name if schema else "",
                "schema_encoding": schema.encoding if schema else "",
                "message_encoding": channel.message_encoding,
            }
            # The schema text must itself be JSON (a JSON Schema), titled with its name.
            if schema is not None:
                title = json.loads(schema.data).get("title")
                if title != schema.name:
                    raise ValueError(f"schema {schema.name} has title {title}")
            msg = json.loads(message.data)
            if topic == "/episode/begin":
                episodes.append(
                    {
                        "index": msg["episode_index"],
                        "task": msg["task"],
                        "seed": msg["seed"],
                        "success": msg["success"],
                        "step_count": msg["step_count"],
                        "log_time": message.log_time,
                    }
                )
            first_step = msg.get("episode_index") == 0 and msg.get("step_index") == 0
            if not first_step or topic in first:
                continue
            if topic == "/camera/points":
                stride = msg["point_stride"]
                values = f32_list(msg["data"])
                first[topic] = {
                    "fields": [f["name"] for f in msg["fields"]],
                    "stride": stride,
                    "values": values,
                }
            elif topic == "/tactile/left/image":
                raw = base64.b64decode(msg["data"])
                if msg["encoding"] == "rgb8":
                    values = list(raw)
                else:
                    values = list(struct.unpack("<%df" % (len(raw) // 4), raw))
                first[topic] = {
                    "width": msg["width"],
                    "height": msg["height"],
                    "encoding": msg["encoding"],
                    "values": values,
                }
            elif topic == "/tactile/left/markers":
                first[topic] = {
                    "rows": msg["rows"],
                    "cols": msg["cols"],
                    "current": f32_list(msg["current"]),
                }
            elif topic == "/robot/state":
                first[topic] = {
                    "time_s": msg["time_s"],
                    "ee_position": msg["ee_position"],
                    "gripper_opening": msg["gripper_opening"],
                }
            elif topic == "/robot/wrench":
                first[topic] = {
                    "frame_id": msg["frame_id"],
                    "force": msg["force"],
                    "torque": msg["torque"],
                }
    report = {
        "metadata": metadata,
        "messages": dict(counts),
        "schemas": schemas,
        "episodes": episodes,
        "first_step": first,
    }
    json.dump(report, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: mcap_interop.py FILE.mcap")
    main(sys.argv[1])
