#!/usr/bin/env python3
"""Write an inflink recording from another program, as docs/recording-format.md describes.

This is the example of the format document, runnable: it writes a tiny stereo recording with
motion-capture style ground truth using only the Python `mcap` package (pip install mcap).
inflink's tests read the file it writes (tests/fixtures/mcap/python-rig.mcap) to prove that a
file made outside inflink, by the document alone, is a valid recording.

    python3 tools/peer/write_rig_recording.py tests/fixtures/mcap/python-rig.mcap
    python3 tools/peer/write_rig_recording.py tests/fixtures/mcap/python-rig-lz4.mcap lz4

The second writes the same records in LZ4 chunks (pip install lz4), so that inflink's LZ4
reading is checked against an encoder it did not write.
"""
import json
import sys

from mcap.writer import CompressionType, Writer

WIDTH, HEIGHT, FPS = 8, 4, 115.0  # per eye; a real LM-010 stream is 640x240 at 115 fps


def frame_bytes(k):
    """A Y8I frame: for each pixel, one left-eye byte then one right-eye byte."""
    out = bytearray()
    for y in range(HEIGHT):
        for x in range(WIDTH):
            out.append((10 * k + x + 8 * y) % 256)  # left eye
            out.append((200 - 10 * k - x) % 256)  # right eye
    return bytes(out)


def truth(k, t_ns):
    """Ground truth from the rig: deflection at each ring station, and the tip."""
    return {
        "seq": k,
        "t_ns": t_ns,
        "deflection": [
            {"ring": i + 1, "s": 0.0095 + 0.038 * i, "x": 0.0001 * k * (i + 1), "y": 0.0}
            for i in range(12)
        ],
        "tip": {"x": 0.0012 * k, "y": 0.0, "z": 0.455, "rotation": 0.01 * k},
        "contact": {"present": k == 2, **({"s": 0.2, "direction": 1.5} if k == 2 else {})},
    }


def main(path, compression="zstd"):
    with open(path, "wb") as f:
        w = Writer(f, compression={"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[compression])
        w.start(profile="inflink", library="write_rig_recording.py")
        # Metadata first: the reader needs the device descriptor before the first frame.
        w.add_metadata(
            "inflink.device",
            {"vid_pid": "f182:0003", "layout": "y8i", "width": str(WIDTH), "height": str(HEIGHT), "fps": str(FPS)},
        )
        raw = w.register_channel(topic="/inflink/raw", message_encoding="inflink.raw", schema_id=0)
        gt = w.register_channel(topic="/inflink/truth", message_encoding="json", schema_id=0)
        period = int(round(1e9 / FPS))
        for k in range(4):
            device_ns = k * period
            host_ns = 1_000_000_000 + device_ns  # the host's clock when the frame arrived
            w.add_message(raw, log_time=host_ns, publish_time=device_ns, sequence=k, data=frame_bytes(k))
            w.add_message(gt, log_time=host_ns, publish_time=host_ns, sequence=k,
                          data=json.dumps(truth(k, host_ns)).encode())
        w.finish()


if __name__ == "__main__":
    main(*sys.argv[1:3])
