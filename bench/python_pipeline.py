#!/usr/bin/env python3
"""The Python equivalent of labflow-vision's benchmarked pipeline, on the same frames.

`cargo bench -p labflow-vision` renders two 1920 x 1080 frames (four 70 mm ArUco markers; five
30 mm QR stickers) and writes them, with the camera's calibration file, to $LABFLOW_BENCH_FRAMES
or <temp dir>/labflow-bench. This script runs on those files what such systems usually do in
Python and prints the per-frame latency of each step:

- markers: cv2.aruco detection (sub-pixel corners) + cv2.solvePnP (SOLVEPNP_IPPE_SQUARE) per marker;
- QR: pyzbar alone, and cv2.detailEnhance followed by pyzbar (the QR sorting study's pipeline);
  OpenCV's own QRCodeDetector.detectAndDecodeMulti for reference.

Needs: pip install opencv-contrib-python pyzbar, and the zbar library (Debian: libzbar0).
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
import tomllib

import cv2
import numpy as np

try:
    from pyzbar import pyzbar
except ImportError as e:  # pyzbar imports, but fails without the zbar shared library.
    sys.exit(f"pyzbar is not usable ({e}); pip install pyzbar and install libzbar0")


def load_camera(path):
    """K and the distortion coefficients from labflow's calibration file."""
    with open(path, "rb") as f:
        c = tomllib.load(f)
    i, d = c["intrinsics"], c["distortion"]
    k = np.array([[i["fx"], 0.0, i["cx"]], [0.0, i["fy"], i["cy"]], [0.0, 0.0, 1.0]])
    dist = np.array([d["k1"], d["k2"], d["p1"], d["p2"], d["k3"]])
    return k, dist


def aruco_detect(name):
    """A detect(image) -> (corners, ids) function for either aruco API (before and after 4.7)."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    if hasattr(cv2.aruco, "ArucoDetector"):
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        detector = cv2.aruco.ArucoDetector(dictionary, params)
        return lambda image: detector.detectMarkers(image)[:2]
    params = cv2.aruco.DetectorParameters_create()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return lambda image: cv2.aruco.detectMarkers(image, dictionary, parameters=params)[:2]


def markers_and_poses(image, detect, k, dist, size_mm):
    corners, ids = detect(image)
    h = size_mm / 2.0
    # The corner order SOLVEPNP_IPPE_SQUARE requires: top-left, top-right, bottom-right, bottom-left.
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    poses = []
    for c in corners:
        ok, rvec, tvec = cv2.solvePnP(obj, c.reshape(4, 2), k, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if ok:
            poses.append((rvec, tvec))
    return [] if ids is None else ids.ravel().tolist(), poses


def pyzbar_only(grey):
    return [r.data.decode("utf-8", "replace") for r in pyzbar.decode(grey)]


def enhanced_pyzbar(bgr):
    enhanced = cv2.detailEnhance(bgr, sigma_s=10, sigma_r=0.15)
    return [r.data.decode("utf-8", "replace") for r in pyzbar.decode(cv2.cvtColor(enhanced, cv2.COLOR_BGR2GRAY))]


def opencv_multi(grey, detector):
    ok, texts, _, _ = detector.detectAndDecodeMulti(grey)
    return [t for t in texts if t] if ok else []


def timed(label, fn, runs):
    """Runs fn once to warm up, then `runs` times; prints per-frame latency and what it found."""
    result = fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    ms = [t * 1000.0 for t in times]
    print(f"{label:<44} median {statistics.median(ms):9.2f} ms  mean {statistics.mean(ms):9.2f} ms  "
          f"min {min(ms):9.2f} ms  ({runs} runs)  -> {result}")


def main():
    default = os.environ.get("LABFLOW_BENCH_FRAMES", os.path.join(tempfile.gettempdir(), "labflow-bench"))
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("frames", nargs="?", default=default, help=f"folder with the frames (default {default})")
    parser.add_argument("--runs", type=int, default=20, help="timed runs per step (default 20)")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's choice)")
    args = parser.parse_args()
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    paths = {name: os.path.join(args.frames, name) for name in ("markers.png", "qr.png", "camera.toml")}
    missing = [p for p in paths.values() if not os.path.exists(p)]
    if missing:
        sys.exit(f"missing {', '.join(missing)}: run `cargo bench -p labflow-vision` first")
    k, dist = load_camera(paths["camera.toml"])
    markers = cv2.imread(paths["markers.png"], cv2.IMREAD_GRAYSCALE)
    qr_grey = cv2.imread(paths["qr.png"], cv2.IMREAD_GRAYSCALE)
    qr_bgr = cv2.cvtColor(qr_grey, cv2.COLOR_GRAY2BGR)
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads; frames {markers.shape[1]} x {markers.shape[0]} from {args.frames}")

    detect = aruco_detect("DICT_4X4_50")
    timed("markers: aruco detect + solvePnP", lambda: sorted(markers_and_poses(markers, detect, k, dist, 70.0)[0]), args.runs)
    timed("qr: pyzbar", lambda: sorted(pyzbar_only(qr_grey)), args.runs)
    timed("qr: detailEnhance + pyzbar", lambda: sorted(enhanced_pyzbar(qr_bgr)), max(3, args.runs // 4))
    detector = cv2.QRCodeDetector()
    timed("qr: cv2.QRCodeDetector.detectAndDecodeMulti", lambda: sorted(opencv_multi(qr_grey, detector)), max(3, args.runs // 4))


if __name__ == "__main__":
    main()
