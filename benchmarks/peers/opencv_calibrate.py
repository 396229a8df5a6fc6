#!/usr/bin/env python3
"""OpenCV side of the `calibrate` comparison.

Detects the 9x6 inner chessboard corners of OpenCV's sample images (left01.jpg ... left14.jpg)
with findChessboardCorners + cornerSubPix (11x11 window, as OpenCV's calibration sample), writes
them in the corner-file format read by `calibrate` (`image_size W H`, `board COLS ROWS SQUARE`,
`VIEW CORNER_ID U V` rows), then runs calibrateCameraExtended with the default flags (fx, fy,
cx, cy, k1, k2, p1, p2, k3) and prints RMS, intrinsics, distortion, standard deviations and the
solve time (median of --repeat runs).

    pip install opencv-python-headless numpy
    python3 benchmarks/peers/opencv_calibrate.py \
        --images ../shared/data/calib/opencv_chessboard_left \
        --write-corners data/calib/opencv_left_corners.txt
    python3 benchmarks/peers/opencv_calibrate.py --corners data/calib/opencv_left_corners.txt
"""
import argparse
import glob
import json
import os
import statistics
import time

import cv2
import numpy as np

COLS, ROWS, SQUARE = 9, 6, 1.0


def detect(images_dir):
    views = []
    size = None
    for path in sorted(glob.glob(os.path.join(images_dir, "left*.jpg"))):
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            continue
        size = (img.shape[1], img.shape[0])
        found, corners = cv2.findChessboardCorners(img, (COLS, ROWS))
        if not found:
            print(f"# {os.path.basename(path)}: board not found")
            continue
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
        corners = cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), criteria)
        views.append((os.path.basename(path), corners.reshape(-1, 2).astype(np.float64)))
    return size, views


def write_corners(path, size, views):
    with open(path, "w") as f:
        f.write("# Chessboard corners of OpenCV's sample images left01..left14 (no left10),\n")
        f.write("# detected with OpenCV %s findChessboardCorners + cornerSubPix (11x11, eps 0.01,\n" % cv2.__version__)
        f.write("# 30 iterations) by benchmarks/peers/opencv_calibrate.py.\n")
        f.write("# Corner k is at (k mod COLS, k div COLS, 0) * SQUARE on the board.\n")
        f.write(f"image_size {size[0]} {size[1]}\n")
        f.write(f"board {COLS} {ROWS} {SQUARE:g}\n")
        for v, (name, corners) in enumerate(views):
            f.write(f"# view {v}: {name}\n")
            for k, (u, vv) in enumerate(corners):
                # float32 values printed exactly (repr of the float64 conversion).
                f.write(f"{v} {k} {repr(float(u))} {repr(float(vv))}\n")


def read_corners(path):
    size = None
    board = None
    views = {}
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            tok = line.split()
            if tok[0] == "image_size":
                size = (int(tok[1]), int(tok[2]))
            elif tok[0] == "board":
                board = (int(tok[1]), int(tok[2]), float(tok[3]))
            else:
                views.setdefault(int(tok[0]), []).append((int(tok[1]), float(tok[2]), float(tok[3])))
    return size, board, views


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", help="folder with left*.jpg")
    ap.add_argument("--write-corners", help="write the detected corners to this file")
    ap.add_argument("--corners", help="read corners from this file instead of detecting")
    ap.add_argument("--repeat", type=int, default=5, help="timed calibration runs (median)")
    ap.add_argument("--json", help="write the results as JSON")
    ap.add_argument("--threads", type=int, default=0, help="cv2.setNumThreads (0: OpenCV's default)")
    args = ap.parse_args()
    if args.threads > 0:
        cv2.setNumThreads(args.threads)

    if args.corners:
        size, (cols, rows, square), views = read_corners(args.corners)
    else:
        size, detected = detect(args.images)
        cols, rows, square = COLS, ROWS, SQUARE
        if args.write_corners:
            write_corners(args.write_corners, size, detected)
        views = {v: [(k, u, vv) for k, (u, vv) in enumerate(c)] for v, (_, c) in enumerate(detected)}

    obj, img = [], []
    for v in sorted(views):
        rows_v = views[v]
        obj.append(np.array([[(k % cols) * square, (k // cols) * square, 0.0] for k, _, _ in rows_v], np.float32))
        img.append(np.array([[u, vv] for _, u, vv in rows_v], np.float32))

    times = []
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        out = cv2.calibrateCameraExtended(obj, img, size, None, None)
        times.append(time.perf_counter() - t0)
    rms, K, dist, rvecs, tvecs, std_intr, std_extr, per_view = out
    dist = dist.ravel()
    std_intr = std_intr.ravel()
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    res = {
        "opencv_version": cv2.__version__,
        "views": len(obj),
        "rms_px": rms,
        "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
        "distortion": [float(x) for x in dist[:5]],
        "std_devs": {n: float(s) for n, s in zip(names, std_intr[:9])},
        "per_view_rms_px": [float(x) for x in per_view.ravel()],
        "solve_time_s": statistics.median(times),
    }
    print(f"OpenCV {cv2.__version__} calibrateCameraExtended, {len(obj)} views")
    print(f"rms_px {rms:.17g}")
    for n in ["fx", "fy", "cx", "cy"]:
        print(f"{n} {res[n]:.17g}  std {res['std_devs'][n]:.6g}")
    for n, d in zip(names[4:], dist[:5]):
        print(f"{n} {d:.17g}  std {res['std_devs'][n]:.6g}")
    print(f"solve_time_s (median of {len(times)}) {res['solve_time_s']:.6f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
