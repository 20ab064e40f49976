"""A Foxglove WebSocket client (the `websockets` package) for the live view test.

Usage: foxglove_live_client.py URL SCHEMA_DIR TIMEOUT_S TOPIC...

Connects to URL with the `foxglove.websocket.v1` subprotocol (retrying until the server
listens), reads serverInfo and advertise, checks that every advertised channel is JSON with a
`jsonschema` schema equal to the committed copy in SCHEMA_DIR, subscribes to each TOPIC and to
`/events`, and reads Message Data frames (opcode 0x01, u32 LE subscription id, u64 LE time
stamp, JSON payload) until the server closes the connection or TIMEOUT_S pass. Every payload
must parse and validate against its channel's schema.

Prints one JSON object: per topic the message count, the entity ids seen, how many messages
came before the task's "ended" log on /events, and the /events log texts. Exits 1 with the
first problem found.
"""
import json
import os
import struct
import sys
import time

import jsonschema
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.websocket.v1"


def fail(msg):
    print(f"foxglove_live_client: {msg}", file=sys.stderr)
    sys.exit(1)


def open_connection(url, deadline):
    last = None
    while time.monotonic() < deadline:
        try:
            ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10, max_size=None)
            if ws.subprotocol != SUBPROTOCOL:
                fail(f"the server selected subprotocol {ws.subprotocol!r}")
            return ws
        except (OSError, TimeoutError) as e:
            last = e
            time.sleep(0.1)
    fail(f"cannot connect to {url}: {last}")


def main(url, schema_dir, timeout_s, topics):
    deadline = time.monotonic() + timeout_s
    with open_connection(url, deadline) as ws:
        follow(ws, schema_dir, deadline, topics)


def follow(ws, schema_dir, deadline, topics):
    info = json.loads(ws.recv(timeout=30))
    if info.get("op") != "serverInfo":
        fail(f"first message is not serverInfo: {info}")
    adv = json.loads(ws.recv(timeout=30))
    if adv.get("op") != "advertise":
        fail(f"second message is not advertise: {adv}")
    channels = {c["topic"]: c for c in adv["channels"]}
    validators = {}
    for c in adv["channels"]:
        if c["encoding"] != "json" or c.get("schemaEncoding") != "jsonschema":
            fail(f"{c['topic']}: encoding {c['encoding']}, schema {c.get('schemaEncoding')}")
        with open(os.path.join(schema_dir, c["schemaName"] + ".json")) as f:
            committed = json.load(f)
        if json.loads(c["schema"]) != committed:
            fail(f"{c['topic']}: the advertised schema differs from {c['schemaName']}.json")
        validators[c["id"]] = jsonschema.validators.validator_for(committed)(committed)
    wanted = list(dict.fromkeys(list(topics) + ["/events"]))
    subs = {}
    for i, topic in enumerate(wanted):
        if topic not in channels:
            fail(f"{topic} is not advertised (only {sorted(channels)})")
        subs[100 + i] = channels[topic]
    ws.send(json.dumps({
        "op": "subscribe",
        "subscriptions": [{"id": s, "channelId": c["id"]} for s, c in subs.items()],
    }))
    result = {t: {"messages": 0, "entities": [], "before_end": 0} for t in wanted}
    events, statuses, ended = [], [], False
    while time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        except TimeoutError:
            break
        except ConnectionClosed:
            break
        if isinstance(frame, str):
            statuses.append(json.loads(frame))
            continue
        if len(frame) < 13 or frame[0] != 0x01:
            fail(f"not a Message Data frame: {frame[:16]!r}")
        sub, stamp = struct.unpack_from("<IQ", frame, 1)
        if sub not in subs:
            fail(f"a frame for subscription {sub}, not one of ours {sorted(subs)}")
        channel = subs[sub]
        try:
            payload = json.loads(frame[13:])
        except ValueError as e:
            fail(f"{channel['topic']}: payload is not JSON: {e}")
        errors = list(validators[channel["id"]].iter_errors(payload))
        if errors:
            fail(f"{channel['topic']}: does not validate against {channel['schemaName']}: {errors[0].message}")
        r = result[channel["topic"]]
        r["messages"] += 1
        if not ended:
            r["before_end"] += 1
        for e in payload.get("entities", []):
            if e["id"] not in r["entities"]:
                r["entities"].append(e["id"])
        if channel["topic"] == "/events":
            events.append(payload["message"])
            if " ended" in payload["message"]:
                ended = True
    print(json.dumps({"topics": result, "events": events, "statuses": statuses,
                      "server": info.get("name")}))


if __name__ == "__main__":
    if len(sys.argv) < 5:
        fail(__doc__)
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4:])
