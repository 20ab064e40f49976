"""Independent MCAP reader for the integration tests (the `mcap` package from PyPI).

Prints one JSON object: the summary's statistics, per-channel counts and, for every message in
file order, [topic, sequence, log_time, publish_time, message_encoding, hex(data)].
"""
import json
import sys

from mcap.reader import make_reader


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        stats = summary.statistics if summary else None
        channels = {}
        messages = []
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            channels.setdefault(channel.topic, 0)
            channels[channel.topic] += 1
            messages.append([
                channel.topic, message.sequence, message.log_time, message.publish_time,
                channel.message_encoding, message.data.hex(),
            ])
        out = {
            "summary_message_count": stats.message_count if stats else None,
            "summary_channel_count": stats.channel_count if stats else None,
            "channel_metadata": {c.topic: dict(c.metadata) for c in summary.channels.values()} if summary else {},
            "channels": channels,
            "messages": messages,
        }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
