"""Independent check of `sarp mcap foxglove IN OUT` (the Python `mcap` reader and `jsonschema`).

Usage: validate_foxglove.py IN.mcap OUT.mcap SCHEMA_DIR

* every raw message of IN is in OUT, in order, on a channel with the same topic, message
  encoding, metadata and schema, with the same sequence, log time, publish time and bytes;
* every other channel of OUT is JSON with a `jsonschema` schema equal to the committed copy in
  SCHEMA_DIR (Foxglove's published schemas), and every one of its messages validates against it.

Prints one JSON object: per Foxglove topic its schema name and message count, and the number of
raw messages compared. Exits 1 with the first problem found.
"""
import json
import os
import sys

import jsonschema
from mcap.reader import make_reader


def fail(msg):
    print(f"validate_foxglove: {msg}", file=sys.stderr)
    sys.exit(1)


def read(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        out = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            out.append((schema, channel, message))
        return out


def main(inp, outp, schema_dir):
    raw_in = read(inp)
    out = read(outp)
    foxglove = [m for m in out if m[1].metadata.get("sarp_foxglove") == "1"]
    raw_out = [m for m in out if m[1].metadata.get("sarp_foxglove") != "1"]
    if len(raw_in) != len(raw_out):
        fail(f"{len(raw_in)} raw messages in, {len(raw_out)} out")
    for i, ((s1, c1, m1), (s2, c2, m2)) in enumerate(zip(raw_in, raw_out)):
        a = (c1.topic, c1.message_encoding, dict(c1.metadata), m1.sequence, m1.log_time,
             m1.publish_time, bytes(m1.data))
        b = (c2.topic, c2.message_encoding, dict(c2.metadata), m2.sequence, m2.log_time,
             m2.publish_time, bytes(m2.data))
        if a != b:
            fail(f"raw message {i} differs: {a[:6]} vs {b[:6]}")
        sa = None if s1 is None else (s1.name, s1.encoding, bytes(s1.data))
        sb = None if s2 is None else (s2.name, s2.encoding, bytes(s2.data))
        if sa != sb:
            fail(f"raw message {i} ({c1.topic}): schema differs")
    validators = {}
    topics = {}
    for schema, channel, message in foxglove:
        if channel.message_encoding != "json":
            fail(f"{channel.topic}: message encoding {channel.message_encoding}")
        if schema is None or schema.encoding != "jsonschema":
            fail(f"{channel.topic}: no jsonschema schema")
        if schema.name not in validators:
            path = os.path.join(schema_dir, f"{schema.name}.json")
            with open(path, "rb") as f:
                committed = f.read()
            if json.loads(committed) != json.loads(bytes(schema.data)):
                fail(f"{channel.topic}: schema {schema.name} differs from {path}")
            doc = json.loads(committed)
            cls = jsonschema.validators.validator_for(doc)
            cls.check_schema(doc)
            validators[schema.name] = cls(doc)
        try:
            value = json.loads(bytes(message.data))
        except ValueError as e:
            fail(f"{channel.topic} message {message.sequence}: not JSON: {e}")
        errors = sorted(validators[schema.name].iter_errors(value), key=lambda e: list(e.path))
        if errors:
            e = errors[0]
            fail(f"{channel.topic} message {message.sequence}: {'/'.join(map(str, e.path))}: {e.message}")
        t = topics.setdefault(channel.topic, {"schema": schema.name, "messages": 0})
        if t["schema"] != schema.name:
            fail(f"{channel.topic}: two schemas")
        t["messages"] += 1
    json.dump({"raw_compared": len(raw_in), "topics": topics}, sys.stdout)


if __name__ == "__main__":
    main(*sys.argv[1:4])
