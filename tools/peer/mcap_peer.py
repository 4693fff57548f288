#!/usr/bin/env python3
"""Regenerate the MCAP peer fixtures: what the reference Python `mcap` reader sees.

For each recording named on the command line it writes a JSON file beside the fixtures with
the metadata records, the channels and, for every message, its channel topic, sequence, log
and publish times and the SHA-256 of its data. inflink's test `python_mcap_reader_agrees`
compares its own reader against these; the Python reader is an independent implementation.

    pip install mcap zstandard lz4
    python3 tools/peer/mcap_peer.py recordings/stereo-bend.mcap tests/fixtures/mcap/stereo-bend.peer.json
    python3 tools/peer/write_rig_recording.py tests/fixtures/mcap/python-rig.mcap
    python3 tools/peer/mcap_peer.py tests/fixtures/mcap/python-rig.mcap tests/fixtures/mcap/python-rig.peer.json
"""
import hashlib
import json
import sys
from importlib.metadata import version

from mcap.reader import make_reader


def describe(path):
    with open(path, "rb") as f:
        r = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        messages = []
        channels = {}
        for _schema, channel, message in r.iter_messages(log_time_order=False):
            channels[channel.topic] = channel.message_encoding
            messages.append({
                "topic": channel.topic,
                "sequence": message.sequence,
                "log_time": message.log_time,
                "publish_time": message.publish_time,
                "sha256": hashlib.sha256(message.data).hexdigest(),
            })
    return {"reader": "python mcap " + version("mcap"), "metadata": metadata, "channels": channels, "messages": messages}


if __name__ == "__main__":
    src, dst = sys.argv[1], sys.argv[2]
    with open(dst, "w") as f:
        json.dump(describe(src), f, indent=1)
        f.write("\n")
