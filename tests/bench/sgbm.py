#!/usr/bin/env python3
"""OpenCV StereoSGBM on a transposed vertical pair, for `cargo bench --bench vision`.

Needs `pip install opencv-python-headless numpy`; exits with status 3 and a message on stderr
when they are missing, so the benchmark can say it skipped SGBM.

The left image is the aligned top image transposed, the right one the aligned bottom image
transposed: a top pixel in row v matched in bottom row v - k becomes a left pixel in column v
matched in right column v - k, i.e. SGBM disparity k >= 0. Both are read as 8-bit grey.

Writes the raw SGBM output (int16, 16 x disparity, row-major, the transposed layout) to --out
and prints one JSON line: the best compute() time over --repeats runs (wall and CPU of all
threads) and the parameters.
"""

import argparse
import json
import sys
import time

try:
    import cv2
    import numpy as np
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"sgbm.py: {e}; install with `pip install opencv-python-headless numpy`", file=sys.stderr)
    sys.exit(3)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--left", required=True)
    ap.add_argument("--right", required=True)
    ap.add_argument("--num-disparities", type=int, required=True,
                    help="disparities searched (rounded up to a multiple of 16)")
    ap.add_argument("--block-size", type=int, default=5)
    ap.add_argument("--mode", choices=["sgbm", "hh", "3way", "hh4"], default="sgbm")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    left = cv2.imread(a.left, cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(a.right, cv2.IMREAD_GRAYSCALE)
    if left is None or right is None or left.shape != right.shape:
        print("sgbm.py: cannot read the pair or the sizes differ", file=sys.stderr)
        return 2
    nd = max(16, -(-a.num_disparities // 16) * 16)
    bs = a.block_size
    mode = {
        "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
        "hh": cv2.STEREO_SGBM_MODE_HH,
        "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        "hh4": cv2.STEREO_SGBM_MODE_HH4,
    }[a.mode]
    # The usual settings of the OpenCV samples (stereo_match.py) for grey input.
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=nd,
        blockSize=bs,
        P1=8 * bs * bs,
        P2=32 * bs * bs,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        preFilterCap=63,
        mode=mode,
    )
    best, best_cpu = float("inf"), float("nan")
    disparity = None
    for _ in range(max(1, a.repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        disparity = sgbm.compute(left, right)
        t, c = time.perf_counter() - t0, time.process_time() - c0
        if t < best:
            best, best_cpu = t, c
    np.ascontiguousarray(disparity, dtype="<i2").tofile(a.out)
    print(json.dumps({
        "seconds": best,
        "cpu_seconds": best_cpu,
        "width": int(left.shape[1]),
        "height": int(left.shape[0]),
        "num_disparities": nd,
        "block_size": bs,
        "mode": a.mode,
        "threads": cv2.getNumThreads(),
        "opencv": cv2.__version__,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
