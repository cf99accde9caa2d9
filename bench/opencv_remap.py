#!/usr/bin/env python3
"""Times OpenCV's cv2.remap doing hemicam's per-frame stitch, beside hemicam, in one run.

The same seven 640 x 480 RGB8 frames (as one 4480 x 480 atlas) and the same remap (float
maps exported from hemicam's table) produce the native-size equirectangular panorama.
OpenCV has no mixing compensation, so the fair comparison is with hemicam's mixing off;
hemicam's figure with mixing on is printed too.

Usage: python3 bench/opencv_remap.py   (creates bench/.venv with opencv-python-headless)
       FRAMES=300 ROUNDS=5 python3 bench/opencv_remap.py
       PHOTOMETRIC=on python3 bench/opencv_remap.py   (hemicam also undoes seven mismatched,
                                                      vignetted cameras' photometry)
       python3 bench/opencv_remap.py --kernel avx2    (hemicam's inner loop forced: scalar,
                                                      avx2 or avx512; default the fastest)
It prints the CPU it ran on (model and SIMD flags) first.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
VENV = os.path.join(HERE, ".venv")


def ensure_venv():
    py = os.path.join(VENV, "bin", "python")
    if os.environ.get("HEMICAM_BENCH_IN_VENV") == "1":
        return
    if not os.path.exists(py):
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
        subprocess.check_call([py, "-m", "pip", "install", "-q", "opencv-python-headless", "numpy"])
    env = dict(os.environ, HEMICAM_BENCH_IN_VENV="1")
    os.execve(py, [py] + sys.argv, env)


def hemicam(*args):
    exe = os.path.join(ROOT, "target", "release", "hemicam")
    if not os.path.exists(exe):
        subprocess.check_call(["cargo", "build", "--release", "-q"], cwd=ROOT)
    out = subprocess.check_output([exe, *args], cwd=ROOT)
    return json.loads(out) if out.strip().startswith(b"{") else None


def cpu():
    """The CPU's model name and the SIMD flags that choose hemicam's kernel."""
    model, flags = "unknown", set()
    try:
        for line in open("/proc/cpuinfo"):
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model == "unknown":
                model = value.strip()
            elif key.strip() in ("flags", "Features") and not flags:
                flags = set(value.split())
    except OSError:
        pass
    simd = [f for f in ("avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512vbmi", "asimd") if f in flags]
    return model, simd


def main():
    parser = argparse.ArgumentParser(description="cv2.remap beside hemicam's stitch, in one run")
    parser.add_argument("--kernel", choices=["scalar", "avx2", "avx512"], help="hemicam's inner loop (default: the fastest this CPU has)")
    args = parser.parse_args()
    ensure_venv()
    import cv2
    import numpy as np

    model, simd = cpu()
    print(f"CPU: {model} ({os.cpu_count()} logical CPUs), SIMD: {' '.join(simd) or 'none'}")
    kernel = ["--kernel", args.kernel] if args.kernel else []

    frames = int(os.environ.get("FRAMES", "100"))
    with tempfile.TemporaryDirectory() as tmp:
        hemicam("bench", "stitch", "--mixing", "off", "--frames", "3", "--export", tmp, "--json")
        w, h = map(int, open(os.path.join(tmp, "size.txt")).read().split())
        atlas = cv2.imread(os.path.join(tmp, "atlas.png"), cv2.IMREAD_COLOR)
        mapx = np.fromfile(os.path.join(tmp, "mapx.f32"), dtype="<f4").reshape(h, w)
        mapy = np.fromfile(os.path.join(tmp, "mapy.f32"), dtype="<f4").reshape(h, w)
    rounds = int(os.environ.get("ROUNDS", "3"))
    photometric = os.environ.get("PHOTOMETRIC", "off")

    # Like hemicam's benchmark, each frame starts from freshly "decoded" input: a copy,
    # untimed, of the pristine atlas (for cv2.remap it changes little either way).
    pristine = atlas.copy()

    def cv_fps(threads):
        cv2.setNumThreads(threads)
        out = np.empty((h, w, 3), np.uint8)
        for _ in range(3):
            cv2.remap(atlas, mapx, mapy, cv2.INTER_LINEAR, dst=out, borderMode=cv2.BORDER_CONSTANT)
        total, best = 0.0, float("inf")
        for _ in range(frames):
            np.copyto(atlas, pristine)
            f = time.perf_counter()
            cv2.remap(atlas, mapx, mapy, cv2.INTER_LINEAR, dst=out, borderMode=cv2.BORDER_CONSTANT)
            took = time.perf_counter() - f
            total += took
            best = min(best, took)
        return frames / total, 1.0 / best

    def ours(threads, mixing):
        r = hemicam("bench", "stitch", "--mixing", mixing, "--photometric", photometric, "--threads", str(threads), "--frames", str(frames), "--json", *kernel)
        ours.kernel = r["kernel"]
        return r["frames_per_s"], 1e3 / r["best_frame_ms"]

    # Rounds of (cv2, hemicam mixing off, hemicam mixing on), interleaved so that a
    # slow spell of the machine hits all three alike; medians and ranges are printed,
    # and the rate of each one's fastest frame (over all rounds): on a shared machine
    # the neighbours' load moves the means, the fastest frame much less.
    rows, fastest = [], []
    for threads in (1, os.cpu_count() or 1):
        runs = [(cv_fps(threads), ours(threads, "off"), ours(threads, "on")) for _ in range(rounds)]
        rows.append((threads, *[sorted(r[k][0] for r in runs) for k in range(3)]))
        fastest.append((threads, *[max(r[k][1] for r in runs) for k in range(3)]))
    med = lambda v: v[len(v) // 2]
    span = lambda v: f"{v[0]:.0f}-{v[-1]:.0f}"
    print(f"7 x 640 x 480 RGB8 -> {w} x {h} equirect, {frames} frames, {rounds} interleaved rounds (median, range), OpenCV {cv2.__version__}, hemicam kernel {ours.kernel}"
          + (", hemicam's photometric correction on (seven mismatched, vignetted cameras)" if photometric == "on" else ""))
    print(f"{'threads':>7}  {'cv2.remap':>16}  {'hemicam':>16}  {'ratio':>6}  {'hemicam+mixing':>16}  {'ratio':>6}")
    for threads, cv, off, on in rows:
        print(
            f"{threads:>7}  {med(cv):>6.1f}/s {span(cv):>8}  {med(off):>6.1f}/s {span(off):>8}  {med(off) / med(cv):>5.2f}x"
            f"  {med(on):>6.1f}/s {span(on):>8}  {med(on) / med(cv):>5.2f}x"
        )
    print("fastest frame, as frames/s:")
    for threads, cv, off, on in fastest:
        print(
            f"{threads:>7}  {cv:>6.1f}/s {'':>8}  {off:>6.1f}/s {'':>8}  {off / cv:>5.2f}x"
            f"  {on:>6.1f}/s {'':>8}  {on / cv:>5.2f}x"
        )


if __name__ == "__main__":
    main()
