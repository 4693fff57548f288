#!/usr/bin/env python3
"""inflink's vision beside OpenCV's on the same frames, in one run, against issue 3's targets.

Alternates short rounds of the vision bench's stereo-frame rows (`cargo bench --bench vision`,
criterion, one thread) and OpenCV's equivalent calls (`opencv_vision.py`'s, one thread) on the
same 30 frames of `stereo-multi` (uniform light) and `stereo-led` (CLAHE 40), so that both see
the same spell of the host's load; prints each round's medians and their ratio, then the median
over the rounds beside the targets (0.3 and 0.8 ms a stereo frame, at most half of OpenCV's).
Each round also gives the host's steal time during it (on a virtual machine, CPU time the
hypervisor gave other guests; a round that lost much ran slow on both sides).

    pip install opencv-python-headless mcap zstandard lz4 numpy
    python3 tools/bench/vision_side_by_side.py [--rounds 6] [--json]

Run from anywhere; it builds the bench first. A round takes about 10 s.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import cv2

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from opencv_vision import eyes, process  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
# (criterion row, recording, CLAHE clip, target in ms)
ROWS = [
    ("stereo frame, uniform light", "recordings/stereo-multi.mcap", None, 0.3),
    ("stereo frame, LED + CLAHE", "recordings/stereo-led.mcap", 40.0, 0.8),
]
FILTER = r"^stereo frame, (uniform light|LED \+ CLAHE)$"


def bench_executable():
    """Builds the vision bench and returns its executable's path."""
    out = subprocess.run(
        ["cargo", "bench", "--bench", "vision", "--no-run", "--message-format=json"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    for line in out.splitlines():
        m = json.loads(line)
        if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "vision" and m.get("executable"):
            return m["executable"]
    sys.exit("cargo did not report the vision bench's executable")


def inflink_medians(exe, seconds):
    """One criterion run of both rows; their medians in ms."""
    subprocess.run(
        [exe, "--bench", FILTER, "--measurement-time", str(seconds), "--warm-up-time", "0.5"],
        cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    medians = []
    for row, _, _, _ in ROWS:
        path = os.path.join(ROOT, "target", "criterion", row, "new", "estimates.json")
        with open(path) as f:
            medians.append(json.load(f)["median"]["point_estimate"] / 1e6)
    return medians


def opencv_median(frames, clip, seconds):
    """Median ms per stereo frame of OpenCV's calls over the frames, for about `seconds`."""
    clahe = cv2.createCLAHE(clip, (8, 8)) if clip is not None else None
    times = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or not times:
        for left, right in frames:
            t = time.perf_counter()
            process(left, clahe)
            process(right, clahe)
            times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def steal_ms():
    """Linux's steal time so far (all CPUs, ms): CPU time the hypervisor gave other guests.
    A round that lost some ran partly on a slower, shared machine; None off Linux."""
    try:
        with open("/proc/stat") as f:
            for line in f:
                fields = line.split()
                if fields and fields[0] == "cpu" and len(fields) > 8:
                    return int(fields[8]) * 10  # USER_HZ, 100 a second
    except OSError:
        pass
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=6, help="alternations of the two sides")
    ap.add_argument("--seconds", type=float, default=1.5, help="per row and side in a round")
    ap.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    exe = bench_executable()
    frames = [eyes(os.path.join(ROOT, rec), 30) for _, rec, _, _ in ROWS]
    rounds = []
    steals = []
    for r in range(a.rounds):
        before = steal_ms()
        ours = inflink_medians(exe, a.seconds)
        theirs = [opencv_median(f, clip, a.seconds) for f, (_, _, clip, _) in zip(frames, ROWS)]
        after = steal_ms()
        steal = after - before if None not in (before, after) else None
        steals.append(steal)
        rounds.append((ours, theirs))
        if not a.json:
            cells = "  ".join(
                f"{row.split(', ', 1)[1]}: {o:.3f} / {t:.2f} ms ({o / t:.3f})"
                for (row, *_), o, t in zip(ROWS, ours, theirs)
            )
            lost = "" if steal is None else f"  steal {steal} ms"
            print(f"round {r + 1}: {cells}{lost}", flush=True)
    summary = []
    for k, (row, rec, clip, target) in enumerate(ROWS):
        ours = statistics.median(x[0][k] for x in rounds)
        theirs = statistics.median(x[1][k] for x in rounds)
        ratio = statistics.median(x[0][k] / x[1][k] for x in rounds)
        summary.append({
            "row": row, "recording": rec, "clahe": clip,
            "inflink_ms": ours, "opencv_ms": theirs, "ratio": ratio,
            "inflink_ms_rounds": [x[0][k] for x in rounds],
            "opencv_ms_rounds": [x[1][k] for x in rounds],
            "target_ms": target, "met_ms": ours <= target, "met_ratio": ratio <= 0.5,
        })
    if a.json:
        print(json.dumps({"opencv": cv2.__version__, "rounds": a.rounds, "steal_ms_rounds": steals,
                          "rows": summary}, indent=2))
        return
    print(f"median over {a.rounds} rounds (inflink / OpenCV {cv2.__version__}, ratio), targets:")
    for s in summary:
        print(
            f"  {s['row']}: {s['inflink_ms']:.3f} / {s['opencv_ms']:.2f} ms ({s['ratio']:.3f}); "
            f"<= {s['target_ms']} ms {'met' if s['met_ms'] else 'NOT met'}, "
            f"<= 0.5 of OpenCV {'met' if s['met_ratio'] else 'NOT met'}"
        )


if __name__ == "__main__":
    main()
