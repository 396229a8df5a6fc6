#!/usr/bin/env python3
"""Side-by-side comparison of our front end (`track` runner) with OpenCV's
goodFeaturesToTrack + calcOpticalFlowPyrLK, same parameters, same evaluation.

    pip install opencv-python-headless numpy
    cargo build --release -p benchmarks --bin track
    python3 benchmarks/peers/opencv_klt.py [--data ../shared/data/vio] [--runs 5] [--json out.json]
        [--only warps,euroc,tum,kitti,rendered] [--rendered FOLDER] [--publish-rate 10]

Both pipelines are VINS-Mono's feature tracker: Shi-Tomasi (quality 0.01, min distance 30,
150 features), pyramidal LK (21x21, maxLevel 3, 30 iterations / eps 0.01), forward-backward
check (0.5 px), border check, fundamental-matrix RANSAC (1 px at focal 460) and the
longest-tracks-first mask. OpenCV runs single-threaded (cv2.setNumThreads(1)).

Publish rate (VINS-Mono's `freq`, --publish-rate, 10 Hz as its EuRoC configuration): both
trackers track every image (KLT, flow-back, border) but run the F-RANSAC, the mask and the new
corners only on published images (VINS-Mono's PUB_THIS_FRAME, the rule of
vins::frontend::PublishRate), and only published images are output. The timed evaluations
(euroc, rendered) use it and report the time per image and per published frame; the
accuracy-only evaluations (warps, tum, kitti) publish every image so that every step is scored.

Our tracker runs in two variants (VARIANTS, or --variants): "ours", the default
(frame-to-frame KLT refined against each track's first-appearance template from its 10th step
on, vins::frontend::TemplateOptions), and "ours_klt" (OpenCV/VINS-Mono semantics:
frame-to-frame KLT only).

Evaluations (each applied identically to every tracker's output):
* warps    - KLT alone on synthetic warps of a real EuRoC frame (shift / rotation / affine;
             bilinear warp J(x) = I(A^-1 (x - t)) computed in numpy exactly like
             vins::image::warp_affine): median error vs A p + t, fraction within 0.5 px.
* euroc    - the 95 static EuRoC frames: ms per frame (alternating runs, medians),
             features per frame, track length, largest drift of a track from where it started.
* tum      - TUM fr1/desk: error of every frame-to-frame track step against the flow from
             depth + ground-truth pose (median, p90; and after removing each pair's median offset).
* kitti    - KITTI 00: Sampson epipolar error of every track step under the GT relative pose.
* rendered - a rendered EuRoC folder (from the `render` runner) with `mav0/cam0/exact.csv`:
             track error vs the exact projection of the 3-D point hit at the first detection.
"""
import argparse
import bisect
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

try:
    import cv2
except ImportError:  # pragma: no cover
    sys.exit("needs opencv-python-headless: pip install opencv-python-headless")

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
TRACK_BIN = os.environ.get("TRACK_BIN", os.path.join(ROOT, "target", "release", "track"))

# Our tracker's variants: the default (OpenCV/VINS-Mono semantics: frame-to-frame KLT only)
# and frame-to-frame KLT refined against each track's first-appearance template.
VARIANTS = {"ours": {}, "ours_klt": {"template": None}}

PARAMS = dict(max_cnt=150, min_dist=30, quality=0.01, win=21, max_level=3, iters=30, eps=0.01,
              f_threshold=1.0, focal=460.0, flow_back=True, flow_back_px=0.5)


# ---------------------------------------------------------------------------- OpenCV tracker
class PublishRate:
    """VINS-Mono's `freq` rule, as vins::frontend::PublishRate: publish while
    round(n / (t - t0)) <= rate; restart the count when within 1 % of the rate; a gap > 1 s or
    time going backwards restarts; rate <= 0 publishes everything."""

    def __init__(self, rate):
        self.rate = rate if rate and rate > 0 else 0.0
        self.t0, self.last, self.n = None, float("-inf"), 0

    def accept(self, t):
        if self.rate == 0.0:
            return True
        if self.t0 is None or t < self.last or t - self.last > 1.0:
            self.t0, self.last, self.n = t, t, 1
            return True
        self.last = t
        span = t - self.t0
        if span <= 0:
            return False
        achieved = self.n / span
        if math.floor(achieved + 0.5) > self.rate:  # Rust's f64::round (half away from 0)
            return False
        if abs(achieved - self.rate) < 0.01 * self.rate:
            self.t0, self.n = t, 0
        self.n += 1
        return True


class OpenCvTracker:
    """VINS-Mono / VINS-Fusion FeatureTracker::readImage with OpenCV calls."""

    def __init__(self, K, dist, size, p=PARAMS, publish_rate=0.0):
        self.K, self.dist, self.size, self.p = K, dist, size, p
        self.gate = PublishRate(publish_rate)
        self.prev_img = None
        self.pts = np.zeros((0, 2), np.float32)
        self.ids = []
        self.cnt = []
        self.next_id = 0
        self.core_ms = 0.0  # time inside the cv2 calls only (no Python bookkeeping)
        self.lk = dict(winSize=(p["win"], p["win"]), maxLevel=p["max_level"],
                       criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p["iters"], p["eps"]))

    def undistort_virtual(self, pts):
        t = time.perf_counter()
        und = cv2.undistortPoints(pts.reshape(-1, 1, 2).astype(np.float64), self.K, self.dist).reshape(-1, 2)
        self.core_ms += (time.perf_counter() - t) * 1e3
        w, h = self.size
        return und * self.p["focal"] + np.array([w / 2.0, h / 2.0])

    def track(self, img, t=0.0):
        """Tracks into `img` taken at `t` (s); the tracks [(id, u, v)] when published, else None."""
        p = self.p
        h, w = img.shape
        publish = self.gate.accept(t)
        if self.prev_img is not None and len(self.pts) > 0:
            t0 = time.perf_counter()
            cur, st, _ = cv2.calcOpticalFlowPyrLK(self.prev_img, img, self.pts, None, **self.lk)
            self.core_ms += (time.perf_counter() - t0) * 1e3
            st = st.reshape(-1).astype(bool)
            if p["flow_back"]:
                t0 = time.perf_counter()
                back, st2, _ = cv2.calcOpticalFlowPyrLK(img, self.prev_img, cur, self.pts.copy(),
                                                        flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self.lk)
                self.core_ms += (time.perf_counter() - t0) * 1e3
                d = np.linalg.norm(back - self.pts, axis=1)
                st &= st2.reshape(-1).astype(bool) & (d <= p["flow_back_px"])
            r = np.round(cur)
            st &= (r[:, 0] >= 1) & (r[:, 1] >= 1) & (r[:, 0] < w - 1) & (r[:, 1] < h - 1)
            prev = self.pts[st]
            self.pts = cur[st]
            self.ids = [i for i, s in zip(self.ids, st) if s]
            self.cnt = [c for c, s in zip(self.cnt, st) if s]
        else:
            prev = self.pts
        self.cnt = [c + 1 for c in self.cnt]
        if not publish:
            self.prev_img = img
            return None
        if p["f_threshold"] > 0 and len(self.pts) >= 8:
            a = self.undistort_virtual(prev)
            b = self.undistort_virtual(self.pts)
            t0 = time.perf_counter()
            _, mask = cv2.findFundamentalMat(a, b, cv2.FM_RANSAC, p["f_threshold"], 0.99)
            self.core_ms += (time.perf_counter() - t0) * 1e3
            if mask is not None:
                keep = mask.reshape(-1).astype(bool)
                self.pts = self.pts[keep]
                self.ids = [i for i, s in zip(self.ids, keep) if s]
                self.cnt = [c for c, s in zip(self.cnt, keep) if s]
        # setMask: longest tracks first.
        mask = np.full((h, w), 255, np.uint8)
        order = sorted(range(len(self.pts)), key=lambda k: -self.cnt[k])
        keep = np.zeros(len(self.pts), bool)
        for k in order:
            x, y = int(round(float(self.pts[k, 0]))), int(round(float(self.pts[k, 1])))
            if 0 <= x < w and 0 <= y < h and mask[y, x] == 255:
                keep[k] = True
                cv2.circle(mask, (x, y), p["min_dist"], 0, -1)
        self.pts = self.pts[keep]
        self.ids = [i for i, s in zip(self.ids, keep) if s]
        self.cnt = [c for c, s in zip(self.cnt, keep) if s]
        n_new = p["max_cnt"] - len(self.pts)
        if n_new > 0:
            t0 = time.perf_counter()
            c = cv2.goodFeaturesToTrack(img, n_new, p["quality"], p["min_dist"], mask=mask)
            self.core_ms += (time.perf_counter() - t0) * 1e3
            if c is not None:
                c = c.reshape(-1, 2).astype(np.float32)
                self.pts = np.vstack([self.pts, c]) if len(self.pts) else c
                self.ids += list(range(self.next_id, self.next_id + len(c)))
                self.cnt += [1] * len(c)
                self.next_id += len(c)
        self.prev_img = img
        return list(zip(self.ids, self.pts[:, 0].tolist(), self.pts[:, 1].tolist()))


def run_opencv(images, K, dist, times=None, publish_rate=0.0):
    """Returns (tracks per published frame [(id, u, v)], ms per image list); the indices of
    the published images in `run_opencv.last_published`. `times` (s) default to 20 Hz."""
    cv2.setNumThreads(1)
    tr = OpenCvTracker(K, dist, (images[0].shape[1], images[0].shape[0]), publish_rate=publish_rate)
    times = times if times is not None else [k * 0.05 for k in range(len(images))]
    frames, ms, published = [], [], []
    cpu = time.thread_time()
    for k, (img, ts) in enumerate(zip(images, times)):
        t = time.perf_counter()
        out = tr.track(img, ts)
        ms.append((time.perf_counter() - t) * 1e3)
        if out is not None:
            frames.append(out)
            published.append(k)
    run_opencv.last_published = published
    # CPU time of this thread per frame (OpenCV runs on it alone): comparable with the
    # `track` runner's cpu_ms_per_frame, and much less load-dependent than wall time.
    run_opencv.last_cpu_ms = (time.thread_time() - cpu) * 1e3 / max(len(images), 1)
    run_opencv.last_core_ms = tr.core_ms / max(len(images), 1)
    return frames, ms


# ---------------------------------------------------------------------------- our tracker
def run_ours(image_dir, intrinsics, config=None, euroc=None, repeat=1, publish_rate=0.0):
    """Runs the `track` binary; returns (tracks per published frame [(id, u, v)], summary
    json); the published stamps (ns) in `run_ours.last_stamps`."""
    with tempfile.TemporaryDirectory() as tmp:
        out, js = os.path.join(tmp, "f.csv"), os.path.join(tmp, "s.json")
        cmd = [TRACK_BIN]
        if euroc:
            cmd += [euroc]
        else:
            cmd += ["--images", image_dir, "--intrinsics", ",".join(map(str, intrinsics))]
        cmd += ["--out", out, "--json", js, "--repeat", str(repeat),
                "--publish-rate", str(publish_rate)]
        if config:
            cfg = os.path.join(tmp, "c.json")
            with open(cfg, "w") as f:
                json.dump(config, f)
            cmd += ["--config", cfg]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        with open(js) as f:
            summary = json.load(f)
        rows = np.loadtxt(out, delimiter=",", comments="#", ndmin=2)
    frames, stamps = [], []
    for t in sorted(set(rows[:, 0].tolist())) if len(rows) else []:
        sel = rows[rows[:, 0] == t]
        frames.append([(int(r[1]), float(r[2]), float(r[3])) for r in sel])
        stamps.append(int(t))
    run_ours.last_stamps = stamps
    return frames, summary


# ---------------------------------------------------------------------------- metrics
def steps(frames):
    """Every frame-to-frame step of a track: (frame i, id, (u0, v0), (u1, v1))."""
    out = []
    for i in range(len(frames) - 1):
        a = {k: (u, v) for k, u, v in frames[i]}
        for k, u, v in frames[i + 1]:
            if k in a:
                out.append((i, k, a[k], (u, v)))
    return out


def stats(errors):
    if not errors:
        return dict(n=0, median=None, p90=None)
    e = np.sort(np.asarray(errors))
    return dict(n=int(len(e)), median=float(np.median(e)), p90=float(e[int(0.9 * (len(e) - 1))]))


def bilinear_warp(img, A, t):
    """J(x) = I(A^-1 (x - t)) with bilinear sampling, replicated border, rounded (as ours)."""
    h, w = img.shape
    Ai = np.linalg.inv(np.asarray(A, np.float64))
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    dx, dy = xs - t[0], ys - t[1]
    sx = (Ai[0, 0] * dx + Ai[0, 1] * dy).astype(np.float32)
    sy = (Ai[1, 0] * dx + Ai[1, 1] * dy).astype(np.float32)
    sx = np.clip(sx, 0, w - 1)
    sy = np.clip(sy, 0, h - 1)
    x0 = np.minimum(np.floor(sx).astype(int), w - 2)
    y0 = np.minimum(np.floor(sy).astype(int), h - 2)
    ax, ay = sx - x0, sy - y0
    f = img.astype(np.float32)
    v = ((1 - ay) * ((1 - ax) * f[y0, x0] + ax * f[y0, x0 + 1])
         + ay * ((1 - ax) * f[y0 + 1, x0] + ax * f[y0 + 1, x0 + 1]))
    return np.clip(np.round(v), 0, 255).astype(np.uint8)


def rotation_about(c, angle, scale):
    s, co = np.sin(angle), np.cos(angle)
    A = np.array([[scale * co, -scale * s], [scale * s, scale * co]])
    return A, np.asarray(c) - A @ np.asarray(c)


def standard_warps(w, h):
    """The warps of vins/src/frontend/tests.rs: small_warps then large_warps."""
    I = np.eye(2)
    c = (w / 2.0, h / 2.0)
    return [("shift 0.37,-0.61", I, np.array([0.37, -0.61])),
            ("shift 3.3,2.7", I, np.array([3.3, 2.7])),
            ("shift 12.4,-7.8", I, np.array([12.4, -7.8])),
            ("shift -25.3,14.6", I, np.array([-25.3, 14.6])),
            ("rot 0.5deg", *rotation_about(c, np.radians(0.5), 1.0)),
            ("rot -0.3deg scale 1.005", *rotation_about(c, np.radians(-0.3), 1.005)),
            ("affine 0.3%", np.array([[1.003, 0.002], [-0.002, 0.997]]), np.array([2.6, -1.4])),
            ("rot 2deg", *rotation_about(c, np.radians(2.0), 1.0)),
            ("rot -1deg scale 1.02", *rotation_about(c, np.radians(-1.0), 1.02)),
            ("affine 1.5%", np.array([[1.01, 0.015], [-0.01, 0.99]]), np.array([4.2, -3.1]))]


def warp_metrics(p0, p1, ok, A, t, w, h, m=12.0):
    errs, good = [], 0
    for (x, y), (u, v), s in zip(p0, p1, ok):
        ex, ey = A @ np.array([x, y]) + t
        if min(ex, ey, x, y) < m or ex > w - m or x > w - m or ey > h - m or y > h - m:
            continue
        good += 1
        if s:
            errs.append(float(np.hypot(u - ex, v - ey)))
    st = stats(errs)
    st["tracked_within_0.5px"] = sum(e < 0.5 for e in errs) / max(good, 1)
    return st


# ---------------------------------------------------------------------------- evaluations
def euroc_paths(data):
    root = os.path.join(data, "euroc_V1_01_easy_micro")
    cam = os.path.join(root, "mav0", "cam0", "data")
    return root, cam, sorted(os.path.join(cam, f) for f in os.listdir(cam) if f.endswith(".png"))


EUROC_K = np.array([[458.654, 0, 367.215], [0, 457.296, 248.375], [0, 0, 1]])
EUROC_D = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0])


def eval_warps(data):
    _, _, files = euroc_paths(data)
    img = cv2.imread(files[0], cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    cv2.setNumThreads(1)
    lk = dict(winSize=(21, 21), maxLevel=3,
              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))
    res = []
    # KLT alone: no flow-back, no RANSAC, min distance 20 (as the Rust warp test).
    cfg = {"flow_back": False, "f_threshold": 0.0, "min_distance": 20.0, "max_features": 150}
    intr = [458.654, 457.296, 367.215, 248.375]
    for name, A, t in standard_warps(w, h):
        J = bilinear_warp(img, A, t)
        c = cv2.goodFeaturesToTrack(img, 150, 0.01, 20).reshape(-1, 2).astype(np.float32)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(img, J, c, None, **lk)
        cvm = warp_metrics(c, p1, st.reshape(-1), A, t, w, h)
        row = dict(warp=name, opencv=cvm)
        for variant, vcfg in VARIANTS.items():
            with tempfile.TemporaryDirectory() as tmp:
                cv2.imwrite(os.path.join(tmp, "0.png"), img)
                cv2.imwrite(os.path.join(tmp, "1.png"), J)
                frames, _ = run_ours(tmp, intr, {**cfg, **vcfg})
            f0 = {k: (u, v) for k, u, v in frames[0]}
            f1 = {k: (u, v) for k, u, v in frames[1]} if len(frames) > 1 else {}
            ids = sorted(f0)
            row[variant] = warp_metrics([f0[k] for k in ids],
                                        [f1.get(k, (np.nan, np.nan)) for k in ids],
                                        [k in f1 for k in ids], A, t, w, h)
        res.append(row)
    return res


def _distort(n, K, D):
    """Pinhole-radtan projection of normalised points (N x 2) to pixels."""
    x, y = n[:, 0], n[:, 1]
    k1, k2, p1, p2 = D[0], D[1], D[2], D[3]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.c_[K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]]


def _undistort(px, K, D):
    """Exact inverse of _distort (cv2.undistortPoints' 5 iterations leave up to ~0.1 px at
    EuRoC's corners; refined here by Newton-like fixed-point steps to 1e-10 px)."""
    n = cv2.undistortPoints(px.reshape(-1, 1, 2).astype(np.float64), K, D).reshape(-1, 2)
    for _ in range(50):
        n = n - (_distort(n, K, D) - px) / np.array([K[0, 0], K[1, 1]])
    return n


def _rotation_residuals(p0, p1, K, D):
    """Residuals (px) after the image motion of a rotating camera: the DLT homography between
    the undistorted normalised points (exact for a pure rotation), mapped back through the
    distortion. An affine fit in distorted pixels is floored by the distortion (a 0.15 deg
    tilt alone leaves p95 ~0.2 px with perfect tracks)."""
    n0, n1 = _undistort(p0, K, D), _undistort(p1, K, D)
    A = np.zeros((2 * len(n0), 9))
    for i, ((x, y), (u, v)) in enumerate(zip(n0, n1)):
        A[2 * i] = [x, y, 1, 0, 0, 0, -u * x, -u * y, -u]
        A[2 * i + 1] = [0, 0, 0, x, y, 1, -v * x, -v * y, -v]
    H = np.linalg.svd(A)[2][-1].reshape(3, 3)
    m = np.c_[n0, np.ones(len(n0))] @ H.T
    return np.linalg.norm(_distort(m[:, :2] / m[:, 2:], K, D) - p1, axis=1)


def drift_and_lengths(frames, K=None, D=None):
    """Residual drift of the tracks alive since frame 0 after the per-frame image motion of a
    rotating camera (the 'static' excerpt rotates ~0.15 deg), as the Rust test measures it
    (and, as `affine`, after a per-frame affine fit in pixels: floored by the distortion);
    mean track length; mean features per frame; number of full-length tracks."""
    K = EUROC_K if K is None else K
    D = EUROC_D if D is None else D
    f0 = {k: (u, v) for k, u, v in frames[0]}
    res, res_affine = [], []
    for f in frames[1:]:
        P = [(f0[k], (u, v)) for k, u, v in f if k in f0]
        if len(P) < 10:
            continue
        X = np.array([[a[0], a[1], 1.0] for a, _ in P])
        Y = np.array([b for _, b in P])
        M = np.linalg.lstsq(X, Y, rcond=None)[0]
        res_affine += np.linalg.norm(X @ M - Y, axis=1).tolist()
        res += _rotation_residuals(X[:, :2], Y, K, D).tolist()
    lengths = {}
    for f in frames:
        for k, _, _ in f:
            lengths[k] = lengths.get(k, 0) + 1
    full = sum(1 for v in lengths.values() if v == len(frames))
    r, ra = np.asarray(res), np.asarray(res_affine)
    drift = dict(median=float(np.median(r)), p95=float(np.percentile(r, 95)), max=float(r.max()),
                 affine=dict(median=float(np.median(ra)), p95=float(np.percentile(ra, 95)),
                             max=float(ra.max())))
    return drift, float(np.mean(list(lengths.values()))), float(np.mean([len(f) for f in frames])), full


def stamp_times(files):
    """Times (s) from the first image of `<ns>.png` files."""
    ns = [int(os.path.splitext(os.path.basename(f))[0]) for f in files]
    return [(n - ns[0]) * 1e-9 for n in ns]


def per_published(ms_per_image, n_images, n_published):
    """A time per image turned into the time per published frame (all images' time)."""
    return ms_per_image * n_images / max(n_published, 1)


def eval_euroc(data, runs, rate):
    root, _, files = euroc_paths(data)
    images = [cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in files]
    times = stamp_times(files)
    ours_ms = {v: [] for v in VARIANTS}
    ours_cpu = {v: [] for v in VARIANTS}
    ours_frames = {}
    cv_ms, cv_core, cv_cpu = [], [], []
    cv_frames = None
    for _ in range(runs):  # alternate
        for variant, vcfg in VARIANTS.items():
            ours_frames[variant], s = run_ours(None, None, config=vcfg or None, euroc=root,
                                               publish_rate=rate)
            ours_ms[variant].append(s["ms_per_frame"])
            ours_cpu[variant].append(s.get("cpu_ms_per_frame") or float("nan"))
        cv_frames, ms = run_opencv(images, EUROC_K, EUROC_D, times, rate)
        cv_ms.append(float(np.mean(ms)))
        cv_core.append(run_opencv.last_core_ms)
        cv_cpu.append(run_opencv.last_cpu_ms)
    n, npub = len(images), len(cv_frames)
    out = dict(frames=n, publish_rate_hz=rate, opencv_published_frames=npub,
               ours_published_frames={v: len(f) for v, f in ours_frames.items()})
    for variant in VARIANTS:
        d, l, f, full = drift_and_lengths(ours_frames[variant])
        out[variant] = dict(ms_per_frame_median=statistics.median(ours_ms[variant]),
                            runs=ours_ms[variant], drift_px=d, mean_track_length=l,
                            mean_features=f, full_tracks=full,
                            time_ratio_over_opencv=statistics.median(ours_ms[variant])
                            / statistics.median(cv_ms),
                            cpu_ms_per_frame_median=statistics.median(ours_cpu[variant]),
                            cpu_ms_per_published_frame_median=per_published(
                                statistics.median(ours_cpu[variant]), n,
                                len(ours_frames[variant])),
                            cpu_time_ratio_over_opencv=statistics.median(
                                [a / b for a, b in zip(ours_cpu[variant], cv_cpu)]))
    cd, cl, cf, cfull = drift_and_lengths(cv_frames)
    out["opencv"] = dict(ms_per_frame_median=statistics.median(cv_ms), runs=cv_ms,
                         cpu_ms_per_frame_median=statistics.median(cv_cpu),
                         cpu_ms_per_published_frame_median=per_published(
                             statistics.median(cv_cpu), n, npub),
                         cv2_calls_only_ms_per_frame_median=statistics.median(cv_core),
                         drift_px=cd, mean_track_length=cl, mean_features=cf, full_tracks=cfull)
    try:
        out["load_average"] = os.getloadavg()
    except OSError:
        pass
    return out


def quat_to_rot(q):  # x y z w
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def slerp(q0, q1, s):
    q0, q1 = np.asarray(q0), np.asarray(q1)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - s) * th) * q0 + np.sin(s * th) * q1) / np.sin(th)


def eval_tum(data, runs):
    root = os.path.join(data, "tum_rgbd_fr1_desk_excerpt")
    K = np.array([[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1]])
    D = np.array([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
    pairs = []
    with open(os.path.join(root, "associate.txt")) as f:
        for line in f:
            a = line.split()
            if len(a) >= 4 and os.path.exists(os.path.join(root, a[1])):
                pairs.append((float(a[0]), a[1], float(a[2]), a[3]))
    gt = np.loadtxt(os.path.join(root, "groundtruth.txt"), comments="#")
    gts = gt[:, 0].tolist()

    def pose(t):
        i = bisect.bisect_left(gts, t)
        i = min(max(i, 1), len(gts) - 1)
        a, b = gt[i - 1], gt[i]
        s = (t - a[0]) / (b[0] - a[0])
        p = a[1:4] + s * (b[1:4] - a[1:4])
        return quat_to_rot(slerp(a[4:8], b[4:8], s)), p

    grays = [cv2.cvtColor(cv2.imread(os.path.join(root, p[1])), cv2.COLOR_BGR2GRAY) for p in pairs]
    depths = [cv2.imread(os.path.join(root, p[3]), cv2.IMREAD_UNCHANGED).astype(np.float64) / 5000.0
              for p in pairs]
    poses = [pose(p[0]) for p in pairs]
    ours = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k, g in enumerate(grays):
            cv2.imwrite(os.path.join(tmp, f"{k:03d}.png"), g)
        for variant, vcfg in VARIANTS.items():
            ours[variant], _ = run_ours(tmp, [517.3, 516.5, 318.6, 255.3, *D.tolist()],
                                        {"max_features": 150, **vcfg})
    cvf, ms = run_opencv(grays, K, D)

    def gt_flow(i, u, v):
        x, y = int(round(u)), int(round(v))
        dep = depths[i]
        if not (1 <= x < dep.shape[1] - 1 and 1 <= y < dep.shape[0] - 1):
            return None
        win = dep[y - 1:y + 2, x - 1:x + 2]
        if np.any(win <= 0) or win.max() - win.min() > 0.02 * win.mean():
            return None  # no depth or a depth edge
        z = dep[y, x]
        n = cv2.undistortPoints(np.array([[[u, v]]], np.float64), K, D).reshape(2)
        X = np.array([n[0] * z, n[1] * z, z])
        Ri, pi = poses[i]
        Rj, pj = poses[i + 1]
        Xw = Ri @ X + pi
        Xj = Rj.T @ (Xw - pj)
        uv, _ = cv2.projectPoints(Xj.reshape(1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        return uv.reshape(2)

    def evaluate(frames):
        per_pair = {}
        for i, k, a, b in steps(frames):
            g = gt_flow(i, *a)
            if g is not None:
                per_pair.setdefault(i, []).append(np.array(b) - g)
        errs, centred = [], []
        for i, d in per_pair.items():
            d = np.array(d)
            errs += np.linalg.norm(d, axis=1).tolist()
            centred += np.linalg.norm(d - np.median(d, axis=0), axis=1).tolist()
        out = stats(errs)
        out["centred"] = stats(centred)
        return out

    out = {v: evaluate(f) for v, f in ours.items()}
    out["opencv"] = evaluate(cvf)
    return out


def eval_kitti(data, runs):
    root = os.path.join(data, "kitti_odometry_00_excerpt")
    d = os.path.join(root, "sequences", "00", "image_0")
    files = sorted(os.path.join(d, f) for f in os.listdir(d) if f.endswith(".png"))
    K = np.array([[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
    P = np.loadtxt(os.path.join(root, "poses", "00.txt"))[:len(files)]
    T = [np.vstack([p.reshape(3, 4), [0, 0, 0, 1]]) for p in P]
    Ki = np.linalg.inv(K)
    F = []
    for i in range(len(files) - 1):
        T10 = np.linalg.inv(T[i + 1]) @ T[i]  # cam i -> cam i+1
        R, t = T10[:3, :3], T10[:3, 3]
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        F.append(Ki.T @ tx @ R @ Ki)
    images = [cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in files]
    ours = {v: run_ours(d, [718.856, 718.856, 607.1928, 185.2157], {"max_features": 150, **c})[0]
            for v, c in VARIANTS.items()}
    cvf, _ = run_opencv(images, K, np.zeros(5))

    def sampson(Fm, a, b):
        x1, x2 = np.array([a[0], a[1], 1.0]), np.array([b[0], b[1], 1.0])
        Fx1, Ftx2 = Fm @ x1, Fm.T @ x2
        e = float(x2 @ Fx1)
        return abs(e) / np.sqrt(Fx1[0] ** 2 + Fx1[1] ** 2 + Ftx2[0] ** 2 + Ftx2[1] ** 2)

    def evaluate(frames):
        return stats([sampson(F[i], a, b) for i, k, a, b in steps(frames)])

    out = {v: dict(evaluate(f), steps=len(steps(f))) for v, f in ours.items()}
    out["opencv"] = dict(evaluate(cvf), steps=len(steps(cvf)))
    return out


RENDER_BIN = os.path.join(ROOT, "target", "release", "render")


def eval_rendered(folder, runs, rate):
    """A folder written by the `render` runner: both trackers on its cam0 images (EuRoC cam0
    calibration), timing alternated, and both track sets scored by `render --score` against
    the exact projections of the 3-D points hit at each track's first pixel."""
    cam = os.path.join(folder, "mav0", "cam0", "data")
    files = sorted(os.path.join(cam, f) for f in os.listdir(cam) if f.endswith(".png"))
    images = [cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in files]
    times = stamp_times(files)
    ours_ms = {v: [] for v in VARIANTS}
    ours_cpu = {v: [] for v in VARIANTS}
    ours, ours_index = {}, {}
    stamp_index = {int(os.path.splitext(os.path.basename(f))[0]): k for k, f in enumerate(files)}
    cv_ms, cv_core, cv_cpu, cvf = [], [], [], None
    for _ in range(runs):
        for variant, vcfg in VARIANTS.items():
            ours[variant], s = run_ours(None, None, config=vcfg or None, euroc=folder,
                                        publish_rate=rate)
            ours_index[variant] = [stamp_index[t] for t in run_ours.last_stamps]
            ours_ms[variant].append(s["ms_per_frame"])
            ours_cpu[variant].append(s.get("cpu_ms_per_frame") or float("nan"))
        cvf, ms = run_opencv(images, EUROC_K, EUROC_D, times, rate)
        cv_index = run_opencv.last_published
        cv_ms.append(float(np.mean(ms)))
        cv_core.append(run_opencv.last_core_ms)
        cv_cpu.append(run_opencv.last_cpu_ms)
    n = len(images)
    out = dict(frames=n, publish_rate_hz=rate, opencv_published_frames=len(cvf),
               opencv_ms_per_frame=statistics.median(cv_ms),
               opencv_cv2_calls_only_ms_per_frame=statistics.median(cv_core),
               opencv_cpu_ms_per_frame=statistics.median(cv_cpu),
               opencv_cpu_ms_per_published_frame=per_published(
                   statistics.median(cv_cpu), n, len(cvf)))
    for variant in VARIANTS:
        out[f"{variant}_published_frames"] = len(ours[variant])
        out[f"{variant}_ms_per_frame"] = statistics.median(ours_ms[variant])
        out[f"{variant}_cpu_ms_per_frame"] = statistics.median(ours_cpu[variant])
        out[f"{variant}_cpu_ms_per_published_frame"] = per_published(
            statistics.median(ours_cpu[variant]), n, len(ours[variant]))
        out[f"{variant}_cpu_time_ratio_over_opencv"] = statistics.median(
            [a / b for a, b in zip(ours_cpu[variant], cv_cpu)])
    with tempfile.TemporaryDirectory() as tmp:
        named = [(v, f, ours_index[v]) for v, f in ours.items()] + [("opencv", cvf, cv_index)]
        for name, frames, index in named:
            path = os.path.join(tmp, f"tracks_{name}.csv")
            with open(path, "w") as f:
                for i, fr in zip(index, frames):
                    for k, u, v in fr:
                        f.write(f"{i},{k},{u:.6f},{v:.6f}\n")
            r = subprocess.run([RENDER_BIN, "--score", folder, "--tracks", path],
                               check=True, capture_output=True, text=True)
            out[name] = json.loads(r.stdout)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data", "vio"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--only", default="warps,euroc,tum,kitti")
    ap.add_argument("--rendered", default=None, help="rendered EuRoC folder for 'rendered'")
    ap.add_argument("--json", default=None)
    ap.add_argument("--publish-rate", type=float, default=10.0,
                    help="publish rate (Hz) of the timed evaluations (euroc, rendered); 0: every image")
    ap.add_argument("--variants", default=None,
                    help='our variants as JSON {name: TrackerOptions overrides}, e.g. '
                         '\'{"ours": {}, "late": {"template": {"first_step": 10}}}\'')
    a = ap.parse_args()
    if a.variants:
        VARIANTS.clear()
        VARIANTS.update(json.loads(a.variants))
    if not os.path.exists(TRACK_BIN):
        sys.exit(f"{TRACK_BIN} missing: cargo build --release -p benchmarks --bin track")
    out = dict(opencv_version=cv2.__version__, params=PARAMS)
    for name in a.only.split(","):
        t = time.time()
        if name == "warps":
            out[name] = eval_warps(a.data)
        elif name == "euroc":
            out[name] = eval_euroc(a.data, a.runs, a.publish_rate)
        elif name == "tum":
            out[name] = eval_tum(a.data, a.runs)
        elif name == "kitti":
            out[name] = eval_kitti(a.data, a.runs)
        elif name == "rendered" and a.rendered:
            out[name] = eval_rendered(a.rendered, a.runs, a.publish_rate)
        print(f"== {name} ({time.time() - t:.1f} s)")
        print(json.dumps(out.get(name), indent=1))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
