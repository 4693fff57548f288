#!/usr/bin/env python3
"""Time OpenCV's equivalent of inflink's per-frame vision on the same frames.

For each stereo frame of a bundled recording, both eyes: (CLAHE,) Otsu threshold, 8-connected
components with stats of the image and of its complement, contours with hierarchy
(RETR_CCOMP, CHAIN_APPROX_NONE) and the moments of every contour. One thread. Prints the
median time per stereo frame, to set beside `cargo bench --bench vision` run just before or
after it on the same machine.

    pip install opencv-python-headless mcap zstandard numpy
    python3 tools/bench/opencv_vision.py recordings/stereo-multi.mcap
    python3 tools/bench/opencv_vision.py recordings/stereo-led.mcap --clahe 40
"""
import argparse
import statistics
import time

import cv2
import numpy as np
from mcap.reader import make_reader


def eyes(path, n):
    out = []
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            if channel.topic != "/inflink/raw":
                continue
            a = np.frombuffer(message.data, np.uint8).reshape(240, 1280)
            out.append((np.ascontiguousarray(a[:, 0::2]), np.ascontiguousarray(a[:, 1::2])))
            if len(out) == n:
                break
    return out


def process(img, clahe):
    if clahe is not None:
        img = clahe.apply(img)
    _, b = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    cv2.connectedComponentsWithStats(b, connectivity=8)
    cv2.connectedComponentsWithStats(255 - b, connectivity=8)
    contours, _ = cv2.findContours(b, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    for c in contours:
        cv2.moments(c)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("recording")
    ap.add_argument("--clahe", type=float)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=40)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    clahe = cv2.createCLAHE(a.clahe, (8, 8)) if a.clahe is not None else None
    frames = eyes(a.recording, a.frames)
    times = []
    for _ in range(a.rounds):
        for left, right in frames:
            t = time.perf_counter()
            process(left, clahe)
            process(right, clahe)
            times.append(time.perf_counter() - t)
    print(f"OpenCV {cv2.__version__}, {a.recording}, clahe={a.clahe}: median {statistics.median(times) * 1e3:.3f} ms per stereo frame over {len(times)}")


if __name__ == "__main__":
    main()
