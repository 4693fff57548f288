#!/usr/bin/env python3
"""Regenerate the vision peer fixtures in tests/fixtures/vision/: what OpenCV and scikit-image
make of a few test images.

inflink's vision tests compare its own grayscale conversion, Otsu threshold, CLAHE, connected
components, raster moments and contour tracing against these files. OpenCV and scikit-image are
independent implementations, so an agreement is evidence that ours is right, and a place where
the two peers disagree with each other is pointed out in the JSON rather than hidden.

    pip install opencv-python-headless scikit-image mcap zstandard numpy pillow
    python3 tools/peer/vision_peer.py

run from the repository root (the script finds the root from its own path, so any working
directory does). It rewrites every file it owns in tests/fixtures/vision/ and nothing else.

Inputs:

* Test images taken from the bundled recordings with the Python `mcap` reader: the messages on
  `/inflink/raw` in file order, the k-th (from 0; it is also the MCAP sequence) being frame k.
  A stereo frame is 640x240 per eye, byte-interleaved (Y8I): even bytes are the left eye, odd
  bytes the right. The mono frame is 640x480 RGB24.
    - bend15_left.png, bend15_right.png   frame 15 of recordings/stereo-bend.mcap
    - contact12_left.png                  frame 12 of recordings/stereo-contact.mcap
    - led10_left.png                      frame 10 of recordings/stereo-led.mcap
    - mono15_rgb.png                      frame 15 of recordings/mono-bend.mcap (RGB)
    - mono15_gray.png                     round(0.2989 R + 0.5870 G + 0.1140 B), half away from 0
    - crop203x117.png                     top-left 203 wide x 117 high of bend15_left.png
* Synthetic binary images (exactly 0 and 255), deterministic:
    - shapes.png  200x150: ellipse, edge-touching rectangle, annulus with a disc in its hole,
                  isolated pixel, one-pixel line, square with a one-pixel spur, rotated
                  rectangle, blob in the bottom-right corner
    - noise.png   160x120: Gaussian noise (numpy default_rng(12345)) blurred with sigma 2.5,
                  > its median -> 255

Outputs:

* gray.json: per gray image its size, OpenCV's and scikit-image's Otsu threshold, the number of
  pixels above OpenCV's threshold, and the CLAHE outputs (cv2.createCLAHE, 8x8 tiles, clip limits
  2.0 and 40.0) saved as <name>.clahe2.png / <name>.clahe40.png.
* <name>.regions.json for shapes, noise and the binarised bend15_left, contact12_left and
  led10_left (led10 through CLAHE 2.0 first; saved as <name>.bin.png): 8-connected components of
  the foreground and of the complement with stats and raster moments (OpenCV; the complement
  also 4-connected, as complement_components_4, the dual that contour holes follow), the same regions
  from scikit-image (area, centroid, inertia eigenvalues, orientation), and OpenCV's contours
  (RETR_CCOMP, CHAIN_APPROX_NONE) with hierarchy, polygon moments (central ones to third
  order) and signed area.

Every JSON records the OpenCV and scikit-image versions it was made with. Coordinates are
[x, y] unless the field says otherwise (scikit-image's centroid is [row, col]).
"""
import json
import os
import sys
from importlib.metadata import version

import cv2
import numpy as np
import skimage
import skimage.filters
import skimage.measure
from mcap.reader import make_reader
from PIL import Image

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.path.join(ROOT, "tests", "fixtures", "vision")
SEED = 12345
MAX_JSON_BYTES = 3_000_000
LONG_CONTOUR = 2000

VERSIONS = {
    "opencv": cv2.__version__,
    "skimage": skimage.__version__,
    "numpy": np.__version__,
    "mcap": version("mcap"),
}
GENERATOR = "tools/peer/vision_peer.py"


# ---------------------------------------------------------------- helpers


def py(v):
    """numpy scalars and arrays to plain Python, recursively."""
    if isinstance(v, dict):
        return {str(k): py(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [py(x) for x in v]
    if isinstance(v, np.ndarray):
        return py(v.tolist())
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


def dumps(v, level=0):
    """JSON with indent=1, except that a list holding only scalars stays on one line (so a
    contour is one point per line, not three lines per point)."""
    pad = " " * level
    inner = " " * (level + 1)
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {dumps(x, level + 1)}" for k, x in v.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(v, list):
        if not v:
            return "[]"
        if all(not isinstance(x, (list, dict)) for x in v):
            return "[" + ", ".join(json.dumps(x, allow_nan=False) for x in v) + "]"
        return "[\n" + ",\n".join(inner + dumps(x, level + 1) for x in v) + "\n" + pad + "]"
    return json.dumps(v, allow_nan=False)


def write_json(name, obj):
    text = dumps(py(obj)) + "\n"
    json.loads(text)  # well-formed
    with open(os.path.join(OUT, name), "w") as f:
        f.write(text)
    return len(text.encode())


def save_png(name, img):
    img = np.ascontiguousarray(img)
    assert img.dtype == np.uint8
    mode = "RGB" if img.ndim == 3 else "L"
    Image.fromarray(img, mode).save(os.path.join(OUT, name), optimize=True)
    back = np.asarray(Image.open(os.path.join(OUT, name)))
    assert back.shape == img.shape and np.array_equal(back, img), name
    return name


def raw_frame(recording, k):
    with open(os.path.join(ROOT, "recordings", recording), "rb") as f:
        n = 0
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic != "/inflink/raw":
                continue
            if n == k:
                return message.data, message.sequence
            n += 1
    raise SystemExit(f"{recording} has no raw frame {k}")


def stereo(recording, k):
    data, seq = raw_frame(recording, k)
    assert len(data) == 307200, len(data)
    a = np.frombuffer(data, np.uint8).reshape(240, 1280)
    return a[:, 0::2].copy(), a[:, 1::2].copy(), seq


def mono(recording, k):
    data, seq = raw_frame(recording, k)
    assert len(data) == 640 * 480 * 3, len(data)
    return np.frombuffer(data, np.uint8).reshape(480, 640, 3).copy(), seq


def rgb_to_gray(rgb):
    x = rgb.astype(np.float64)
    y = 0.2989 * x[..., 0] + 0.5870 * x[..., 1] + 0.1140 * x[..., 2]
    # half away from zero; y >= 0 so that is floor(y + 0.5) (np.round would round half to even)
    return np.clip(np.floor(y + 0.5), 0, 255).astype(np.uint8)


def otsu_cv(img):
    return int(cv2.threshold(img, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[0])


def clahe(img, clip):
    return cv2.createCLAHE(clipLimit=clip, tileGridSize=(8, 8)).apply(img)


def binarise(img, t):
    return np.where(img > t, 255, 0).astype(np.uint8)


# ---------------------------------------------------------------- synthetic images


def make_shapes():
    img = np.zeros((150, 200), np.uint8)
    cv2.ellipse(img, (50, 40), (30, 12), 30, 0, 360, 255, -1)
    img[0:10, 0:15] = 255  # x 0..14, y 0..9: touches the left and top edges
    cv2.circle(img, (140, 50), 25, 255, -1)  # annulus: outer disc ...
    cv2.circle(img, (140, 50), 12, 0, -1)  # ... minus the inner one
    cv2.circle(img, (140, 50), 3, 255, -1)  # a disc inside the hole
    img[100, 10] = 255  # isolated pixel
    img[120, 30:61] = 255  # one-pixel line (30,120)-(60,120)
    img[100:110, 90:100] = 255  # spur: square (90,100)-(99,109) ...
    img[104, 100:111] = 255  # ... with a line (100,104)-(110,104) sticking out
    box = cv2.boxPoints(((160, 120), (40, 14), 25))
    cv2.fillPoly(img, [np.round(box).astype(np.int32)], 255)
    cv2.circle(img, (199, 149), 8, 255, -1)  # blob in the bottom-right corner
    assert set(np.unique(img)) <= {0, 255}
    return img, np.round(box).astype(np.int32)


def make_noise():
    rng = np.random.default_rng(SEED)
    noise = rng.standard_normal((120, 160))
    blurred = cv2.GaussianBlur(noise, (0, 0), 2.5)
    return binarise(blurred, np.median(blurred))


# ---------------------------------------------------------------- regions


def first_pixels(labels, n):
    """[x, y] of the first pixel of labels 0..n-1 in raster order."""
    flat = labels.ravel()
    ids, idx = np.unique(flat, return_index=True)
    w = labels.shape[1]
    out = {}
    for i, j in zip(ids, idx):
        out[int(i)] = [int(j % w), int(j // w)]
    assert len(out) == n, (len(out), n)
    return out


MOMENT_KEYS = ["m00", "m10", "m01", "m20", "m11", "m02", "mu20", "mu11", "mu02"]
# Contours also carry their central third moments (inflink computes them for ring edges).
THIRD_KEYS = ["mu30", "mu21", "mu12", "mu03"]


def cv_components(binary, connectivity=8):
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=connectivity)
    first = first_pixels(labels, n)
    w = binary.shape[1]
    comps = []
    for k in range(1, n):
        m = cv2.moments((labels == k).astype(np.uint8), binaryImage=True)
        x, y, bw, bh, area = stats[k]
        comps.append({
            "first_pixel": first[k],
            "area": int(area),
            "bbox": [int(x), int(y), int(bw), int(bh)],
            "centroid": [float(centroids[k][0]), float(centroids[k][1])],
            "moments": {key: float(m[key]) for key in MOMENT_KEYS},
        })
    comps.sort(key=lambda c: c["first_pixel"][1] * w + c["first_pixel"][0])
    return comps


def sk_components(binary):
    labels = skimage.measure.label(binary > 0, connectivity=2)
    props = skimage.measure.regionprops(labels)
    first = first_pixels(labels, len(props) + 1) if props else {}
    w = binary.shape[1]
    out = []
    for r in props:
        ev = r.inertia_tensor_eigvals
        out.append({
            "first_pixel": first[r.label],
            "area": int(r.area),
            "centroid": [float(r.centroid[0]), float(r.centroid[1])],
            "inertia_tensor_eigvals": [float(ev[0]), float(ev[1])],
            "orientation": float(r.orientation),
        })
    out.sort(key=lambda c: c["first_pixel"][1] * w + c["first_pixel"][0])
    return out


def cv_contours(binary):
    found = cv2.findContours(binary.copy(), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    contours, hierarchy = found[-2], found[-1]
    out = []
    if hierarchy is None:
        return out
    hierarchy = hierarchy.reshape(-1, 4)
    for c, h in zip(contours, hierarchy):
        m = cv2.moments(c)
        moments = {key: float(m[key]) for key in MOMENT_KEYS + THIRD_KEYS}
        moments["signed_area"] = float(cv2.contourArea(c, oriented=True))
        out.append({
            "points": c.reshape(-1, 2).tolist(),
            "length": int(len(c)),
            "hierarchy": [int(v) for v in h],
            "is_hole": bool(h[3] != -1),
            "moments": moments,
        })
    return out


def regions(name, file, binary, source):
    assert binary.dtype == np.uint8 and set(np.unique(binary)) <= {0, 255}
    h, w = binary.shape
    doc = {
        "generator": GENERATOR,
        "versions": VERSIONS,
        "file": file,
        "source": source,
        "width": w,
        "height": h,
        "foreground_pixels": int((binary > 0).sum()),
        "components": cv_components(binary),
        "complement_components": cv_components(255 - binary),
        # Not asked for by the tests' brief, but the usual dual of 8-connected foreground: the
        # holes that findContours reports (RETR_CCOMP) are the 4-connected background components
        # that do not touch the border, which the 8-connected complement merges.
        "complement_components_4": cv_components(255 - binary, connectivity=4),
        "skimage": sk_components(binary),
        "contours": cv_contours(binary),
    }
    size = write_json(f"{name}.regions.json", doc)
    if size > MAX_JSON_BYTES:
        dropped = 0
        for c in doc["contours"]:
            if c["length"] > LONG_CONTOUR:
                del c["points"]
                dropped += 1
        doc["note"] = (f"points omitted for the {dropped} contours longer than {LONG_CONTOUR} "
                       f"points, to keep this file under {MAX_JSON_BYTES} bytes")
        size = write_json(f"{name}.regions.json", doc)
    return doc, size


# ---------------------------------------------------------------- main


def gray_entry(file, img, source, clahe_files=None):
    h, w = img.shape
    t = otsu_cv(img)
    e = {
        "file": file,
        "source": source,
        "width": w,
        "height": h,
        "otsu_cv": t,
        "otsu_skimage": py(skimage.filters.threshold_otsu(img)),
        "foreground": int((img > t).sum()),
    }
    if clahe_files:
        e["clahe"] = clahe_files
    return e


def main():
    os.makedirs(OUT, exist_ok=True)
    gray = {}  # name -> (image, source)

    l, r, seq = stereo("stereo-bend.mcap", 15)
    gray["bend15_left"] = (l, f"recordings/stereo-bend.mcap raw frame 15 (sequence {seq}), left eye")
    gray["bend15_right"] = (r, f"recordings/stereo-bend.mcap raw frame 15 (sequence {seq}), right eye")
    l, _, seq = stereo("stereo-contact.mcap", 12)
    gray["contact12_left"] = (l, f"recordings/stereo-contact.mcap raw frame 12 (sequence {seq}), left eye")
    l, _, seq = stereo("stereo-led.mcap", 10)
    gray["led10_left"] = (l, f"recordings/stereo-led.mcap raw frame 10 (sequence {seq}), left eye")
    rgb, seq = mono("mono-bend.mcap", 15)
    save_png("mono15_rgb.png", rgb)
    mono_src = f"recordings/mono-bend.mcap raw frame 15 (sequence {seq}), RGB24"

    entries = []
    clahe2 = {}
    for name in ["bend15_left", "bend15_right", "contact12_left", "led10_left"]:
        img, src = gray[name]
        save_png(f"{name}.png", img)
        files = {}
        for clip, suffix in [(2.0, "clahe2"), (40.0, "clahe40")]:
            out = clahe(img, clip)
            files[repr(clip)] = save_png(f"{name}.{suffix}.png", out)
            if clip == 2.0:
                clahe2[name] = out
        entries.append(gray_entry(f"{name}.png", img, src, files))

    g = rgb_to_gray(rgb)
    save_png("mono15_gray.png", g)
    entries.append(gray_entry("mono15_gray.png", g,
                              mono_src + " -> round(0.2989 R + 0.5870 G + 0.1140 B), half away from zero"))

    crop = gray["bend15_left"][0][:117, :203].copy()
    save_png("crop203x117.png", crop)
    files = {"2.0": save_png("crop203x117.clahe2.png", clahe(crop, 2.0))}
    entries.append(gray_entry("crop203x117.png", crop,
                              "bend15_left.png, top-left 203 wide x 117 high", files))

    write_json("gray.json", {
        "generator": GENERATOR,
        "versions": VERSIONS,
        "clahe": "cv2.createCLAHE(clipLimit=c, tileGridSize=(8, 8)).apply(img)",
        "otsu_cv": "cv2.threshold(img, 0, 255, THRESH_BINARY | THRESH_OTSU)[0]",
        "otsu_skimage": "skimage.filters.threshold_otsu(img)",
        "foreground": "pixels > otsu_cv",
        "images": entries,
    })

    # binary images
    shapes, box = make_shapes()
    noise = make_noise()
    binaries = [
        ("shapes", save_png("shapes.png", shapes),
         f"synthetic, see {GENERATOR} make_shapes (rotated rectangle corners {box.tolist()})",
         shapes),
        ("noise", save_png("noise.png", noise),
         f"synthetic: numpy default_rng({SEED}).standard_normal((120, 160)), "
         "cv2.GaussianBlur ksize (0,0) sigma 2.5, > median -> 255", noise),
    ]
    for name in ["bend15_left", "contact12_left"]:
        img = gray[name][0]
        t = otsu_cv(img)
        b = binarise(img, t)
        binaries.append((f"{name}.bin", save_png(f"{name}.bin.png", b),
                         f"{name}.png > otsu_cv ({t})", b))
    t = otsu_cv(clahe2["led10_left"])
    b = binarise(clahe2["led10_left"], t)
    binaries.append(("led10_left.bin", save_png("led10_left.bin.png", b),
                     f"led10_left.clahe2.png > its otsu_cv ({t})", b))

    print(f"opencv {cv2.__version__}, scikit-image {skimage.__version__}, numpy {np.__version__}")
    print()
    print(f"{'gray image':24} {'otsu_cv':>7} {'otsu_sk':>8} {'fg':>7}")
    for e in entries:
        print(f"{e['file']:24} {e['otsu_cv']:7} {e['otsu_skimage']!s:>8} {e['foreground']:7}")
    print()
    print("cc: 8-connected components, cc~8 / cc~4: of the complement, sk: scikit-image regions")
    print(f"{'binary image':24} {'fg':>5} {'cc':>5} {'cc~8':>5} {'cc~4':>5} {'sk':>5} {'cont':>5} {'holes':>5} {'json':>9}")
    for name, file, src, b in binaries:
        doc, size = regions(name, file, b, src)
        holes = sum(c["is_hole"] for c in doc["contours"])
        print(f"{file:24} {doc['foreground_pixels']:5} {len(doc['components']):5} "
              f"{len(doc['complement_components']):5} {len(doc['complement_components_4']):5} "
              f"{len(doc['skimage']):5} "
              f"{len(doc['contours']):5} {holes:5} {size:9}" + ("  (points trimmed)" if "note" in doc else ""))


if __name__ == "__main__":
    sys.exit(main())
