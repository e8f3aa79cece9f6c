"""Reads a drow MCAP recording with the `mcap` Python package (an independent reader) and prints
one JSON summary: each channel's topic, message encoding, schema name and encoding and message
count (from the summary section), and the first message of each JSON channel, decoded.

    python read_recording.py RUN.mcap
"""
import json
import sys

from mcap.reader import make_reader


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            raise SystemExit(f"{path}: no summary section (was the recording closed?)")
        channels = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            channels[ch.topic] = {
                "encoding": ch.message_encoding,
                "schema": schema.name if schema else None,
                "schema_encoding": schema.encoding if schema else None,
                "count": summary.statistics.channel_message_counts.get(cid, 0),
            }
        first = {}
        seqs = []
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding != "json":
                continue
            record = json.loads(message.data)
            first.setdefault(channel.topic, record)
            if schema.name == "drow.Detections":
                seqs.append(record["seq"])
    print(json.dumps({"channels": channels, "first": first, "detection_seqs": seqs}))


if __name__ == "__main__":
    main(sys.argv[1])
