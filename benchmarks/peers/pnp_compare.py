#!/usr/bin/env python3
"""PnP side by side: our DLS (global), DLS + LM, EPnP + LM against OpenCV's SOLVEPNP_SQPNP and
SOLVEPNP_EPNP + solvePnPRefineLM on the same random scenes.

    cargo run --release -p vins --example pnp_compare -- /tmp/pnp_scenes.json 50
    python3 benchmarks/peers/pnp_compare.py /tmp/pnp_scenes.json

Needs numpy and opencv-python-headless (PyPI). Per (n, sigma) the table gives the median
rotation error (deg), the median translation error (% of the distance), the median RMS
reprojection error (px), the share of scenes where the method reached the lowest reprojection
error found by any method (within 1e-6 px), failures, and the median time per call (our
methods timed inside Rust; OpenCV's through the Python binding, which adds a few us).
"""

import json
import sys
import time

import cv2
import numpy as np


def quat_wxyz_to_matrix(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_error_deg(r_est, r_true):
    c = (np.trace(r_est.T @ r_true) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def rms_px(r, t, pw, uv, focal):
    pc = pw @ r.T + t
    if np.any(pc[:, 2] <= 0):
        return 1e6
    proj = pc[:, :2] / pc[:, 2:3]
    return float(focal * np.sqrt(np.mean(np.sum((proj - uv) ** 2, axis=1))))


def opencv_methods(scene):
    pw = np.asarray(scene["points_w"], dtype=np.float64)
    uv = np.asarray(scene["uv"], dtype=np.float64)
    f, cx, cy = scene["focal"], scene["cx"], scene["cy"]
    k = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1]], dtype=np.float64)
    px = np.column_stack([f * uv[:, 0] + cx, f * uv[:, 1] + cy])
    r_true = quat_wxyz_to_matrix(scene["truth_q_wxyz"])
    t_true = np.asarray(scene["truth_t"])
    out = []
    for name in ["OpenCV SQPnP", "OpenCV EPnP + LM"]:
        t0 = time.perf_counter()
        try:
            if name == "OpenCV SQPnP":
                ok, rvec, tvec = cv2.solvePnP(pw, px, k, None, flags=cv2.SOLVEPNP_SQPNP)
            else:
                ok, rvec, tvec = cv2.solvePnP(pw, px, k, None, flags=cv2.SOLVEPNP_EPNP)
                if ok:
                    rvec, tvec = cv2.solvePnPRefineLM(pw, px, k, None, rvec, tvec)
        except cv2.error:
            ok = False
        micros = (time.perf_counter() - t0) * 1e6
        if not ok:
            out.append({"method": name, "ok": False, "micros": micros})
            continue
        r, _ = cv2.Rodrigues(rvec)
        t = tvec.reshape(3)
        out.append(
            {
                "method": name,
                "ok": True,
                "rot_deg": rotation_error_deg(r, r_true),
                "trans_pct": float(100 * np.linalg.norm(t - t_true) / np.linalg.norm(t_true)),
                "rms_px": rms_px(r, t, pw, uv, f),
                "micros": micros,
            }
        )
    return out


def main():
    path = sys.argv[1] if len(sys.argv) > 1 else "/tmp/pnp_scenes.json"
    with open(path) as fh:
        scenes = json.load(fh)["scenes"]
    groups = {}
    for s in scenes:
        results = s["results"] + opencv_methods(s)
        best = min(r["rms_px"] for r in results if r["ok"])
        for r in results:
            r["best"] = r["ok"] and r["rms_px"] <= best + 1e-6
        groups.setdefault((s["n"], s["sigma_px"]), []).append(results)
    methods = [r["method"] for r in groups[next(iter(groups))][0]]
    print("| n | σ (px) | method | rot. err. (deg, median) | trans. err. (%, median) "
          "| RMS reproj. (px, median) | reached best | failures | time (µs, median) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (n, sigma), rows in sorted(groups.items()):
        for m in methods:
            rs = [row[i] for row in rows for i in range(len(row)) if row[i]["method"] == m]
            ok = [r for r in rs if r["ok"]]
            med = lambda key: float(np.median([r[key] for r in ok])) if ok else float("nan")
            share = sum(r["best"] for r in rs) / len(rs)
            print(
                f"| {n} | {sigma:g} | {m} | {med('rot_deg'):.2e} | {med('trans_pct'):.2e} "
                f"| {med('rms_px'):.3f} | {100 * share:.0f} % | {len(rs) - len(ok)} "
                f"| {float(np.median([r['micros'] for r in rs])):.0f} |"
            )


if __name__ == "__main__":
    main()
