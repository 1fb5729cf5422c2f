#!/usr/bin/env python3
"""The paper's identification pipeline in OpenCV, single-threaded, on the frames and truth that
`cargo run --release -p slp-perception --example identify_frames -- render DIR` writes: threshold,
Canny, external contours, minAreaRect, and slp's default filters (more than 20 contour points,
length >= 12 px and breadth >= 8 px, contour area / rectangle area > 0.85, no corner within 2 px
of the border). Prints the same table as the Rust side: time per frame (p50, p99; decoding not
included), recall, false detections, centre, size and angle errors.

Two thresholds: Otsu's (the paper's OpenCV pipeline) and slp's default fixed level, 180.

Usage: opencv-identify-bench.py DIR [ROUNDS]
"""

import json
import math
import sys
import time

import cv2
import numpy as np

MIN_POINTS = 20
MIN_LENGTH_PX = 12.0
MIN_BREADTH_PX = 8.0
MIN_AREA_RATIO = 0.85
BORDER_MARGIN_PX = 2.0
CANNY_LOW, CANNY_HIGH = 50, 100


def identify(img, fixed_level):
    """Boxes in a grey image as (u, v, length, breadth, theta) in slp's image convention: pixel
    (i, j) centred at (i + 0.5, j + 0.5), theta of the length axis from +u towards +v."""
    if fixed_level is None:
        _, mask = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    else:
        _, mask = cv2.threshold(img, fixed_level, 255, cv2.THRESH_BINARY)
    edges = cv2.Canny(mask, CANNY_LOW, CANNY_HIGH)
    contours, _ = cv2.findContours(edges, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    h, w = img.shape
    out = []
    for c in contours:
        if len(c) <= MIN_POINTS:
            continue
        (cx, cy), (rw, rh), angle = cv2.minAreaRect(c)
        length, breadth = max(rw, rh), min(rw, rh)
        if length < MIN_LENGTH_PX or breadth < MIN_BREADTH_PX:
            continue
        if cv2.contourArea(c) / max(rw * rh, 1e-9) <= MIN_AREA_RATIO:
            continue
        corners = cv2.boxPoints(((cx, cy), (rw, rh), angle)) + 0.5
        if (
            corners.min() < BORDER_MARGIN_PX
            or corners[:, 0].max() > w - BORDER_MARGIN_PX
            or corners[:, 1].max() > h - BORDER_MARGIN_PX
        ):
            continue
        theta = math.radians(angle) if rw >= rh else math.radians(angle + 90.0)
        out.append((cx + 0.5, cy + 0.5, length, breadth, wrap_half_pi(theta)))
    return out


def wrap_half_pi(a):
    t = math.fmod(a, math.pi)
    if t < 0:
        t += math.pi
    return t - math.pi if t > math.pi / 2 else t


def angle_error(a, b, period):
    d = math.fmod(a - b, period)
    if d < 0:
        d += period
    return min(d, period - d)


def score(truth, results):
    """Matches each truth box to the nearest unused detection within half its breadth."""
    s = {"truth": 0, "found": 0, "false": 0, "center": [], "size": [], "angle": []}
    for frame, dets in zip(truth["frames"], results):
        used = [False] * len(dets)
        for t in frame["boxes"]:
            s["truth"] += 1
            best = None
            for i, d in enumerate(dets):
                if used[i]:
                    continue
                e = math.hypot(d[0] - t["center_px"][0], d[1] - t["center_px"][1])
                if best is None or e < best[1]:
                    best = (i, e)
            if best is None or best[1] > t["breadth_px"] / 2:
                continue
            i, e = best
            used[i] = True
            s["found"] += 1
            d = dets[i]
            s["center"].append(e)
            s["size"].append(max(abs(d[2] - t["length_px"]), abs(d[3] - t["breadth_px"])))
            period = math.pi / 2 if t["square"] else math.pi
            s["angle"].append(math.degrees(angle_error(t["theta_rad"], d[4], period)))
        s["false"] += used.count(False)
    return s


def quantile(v, q):
    """The value at fraction q of v sorted (nearest rank), as the Rust side computes it."""
    if not v:
        return float("nan")
    v = sorted(v)
    i = min(max(math.ceil(q * len(v)), 1), len(v)) - 1
    return v[i]


def mean(v):
    return sum(v) / max(len(v), 1)


def print_header():
    print(
        f"{'pipeline':<34} {'p50 ms':>8} {'p99 ms':>8} {'recall':>9} {'false':>6} "
        f"{'centre px':>13} {'size px':>13} {'angle deg':>13}"
    )
    print(f"{'':<34} {'':>8} {'':>8} {'':>9} {'':>6} {'mean / max':>13} {'mean / max':>13} {'mean / max':>13}")


def print_row(name, times, s):
    def pair(v):
        return f"{mean(v):>6.3f}/{quantile(v, 1.0):<6.3f}"

    print(
        f"{name:<34} {quantile(times, 0.5):>8.3f} {quantile(times, 0.99):>8.3f} "
        f"{s['found']:>4}/{s['truth']:<4} {s['false']:>6} "
        f"{pair(s['center'])} {pair(s['size'])} {pair(s['angle'])}"
    )


def main():
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: opencv-identify-bench.py DIR [ROUNDS]")
    folder = sys.argv[1]
    rounds = int(sys.argv[2]) if len(sys.argv) == 3 else 10
    cv2.setNumThreads(1)
    try:
        with open(f"{folder}/truth.json", encoding="utf-8") as f:
            truth = json.load(f)
        frames = truth["frames"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as e:
        sys.exit(f"{folder}/truth.json: {e!r}")
    if not frames:
        sys.exit(f"{folder}/truth.json lists no frames")
    images = []
    for frame in truth["frames"]:
        img = cv2.imread(f"{folder}/{frame['file']}", cv2.IMREAD_GRAYSCALE)
        if img is None:
            sys.exit(f"{folder}/{frame['file']}: not an image OpenCV can read")
        images.append(img)
    n_boxes = sum(len(f["boxes"]) for f in truth["frames"])
    print(
        f"OpenCV {cv2.__version__}, numpy {np.__version__}, {cv2.getNumThreads()} thread "
        f"({len(images)} frames, {n_boxes} boxes, {rounds} rounds; times exclude decoding)"
    )
    print_header()
    for name, level in (("OpenCV paper pipeline, Otsu", None), ("OpenCV paper pipeline, fixed 180", 180)):
        times = []
        results = []
        for r in range(max(rounds, 1)):
            for img in images:
                t = time.perf_counter()
                dets = identify(img, level)
                times.append((time.perf_counter() - t) * 1e3)
                if r == 0:
                    results.append(dets)
        print_row(name, times, score(truth, results))


if __name__ == "__main__":
    main()
