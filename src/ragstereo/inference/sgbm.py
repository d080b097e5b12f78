"""Classical references: OpenCV StereoSGBM, and the constant mean-disparity predictor.

OpenCV is an optional extra (``pip install ragstereo[sgbm]``).
"""

from __future__ import annotations

import numpy as np


def _cv2():
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise RuntimeError("OpenCV is needed for SGBM: pip install 'ragstereo[sgbm]'") from exc
    return cv2


def fill_gaps(disp: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid pixels row by row with the smaller (farther) of the nearest valid values to
    their left and right (the KITTI devkit's background interpolation); rows with no valid
    pixel become 0."""
    out = disp.astype(np.float32).copy()
    h, w = disp.shape
    idx = np.arange(w)
    for y in range(h):
        ok = valid[y]
        if not ok.any():
            out[y] = 0
            continue
        left_idx = np.maximum.accumulate(np.where(ok, idx, -1))
        right_idx = np.minimum.accumulate(np.where(ok, idx, w)[::-1])[::-1]
        left_val = np.where(left_idx >= 0, disp[y, np.clip(left_idx, 0, w - 1)], np.inf)
        right_val = np.where(right_idx < w, disp[y, np.clip(right_idx, 0, w - 1)], np.inf)
        out[y] = np.where(ok, disp[y], np.minimum(left_val, right_val))
    return out


BLOCKS = range(1, 52, 2)  # OpenCV's SGBM takes an odd block; past 51 px it crashes or matches nothing


def check_block(block: int) -> int:
    """``block`` where SGBM can use it (odd, 1-51); else a ValueError."""
    if isinstance(block, bool) or not isinstance(block, int) or block not in BLOCKS:
        raise ValueError(f"the SGBM block size must be odd, from 1 to 51 px, got {block!r}")
    return block


def sgbm_disparity(left: np.ndarray, right: np.ndarray, max_disp: int, block: int = 5,
                   fill: bool = True) -> np.ndarray:
    """Disparity (H, W) of a float RGB pair in [0, 1] by semi-global block matching.

    Invalid matches (occlusions, failed uniqueness checks) are filled with :func:`fill_gaps`
    when ``fill``, so the result is dense like a learned model's; otherwise they are 0.
    """
    check_block(block)
    cv2 = _cv2()
    num = int(np.ceil(max(max_disp, 16) / 16) * 16)
    to_grey = lambda im: cv2.cvtColor(np.clip(im * 255, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=block,
                                    P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1,
                                    uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                    mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    raw = matcher.compute(to_grey(left), to_grey(right)).astype(np.float32) / 16.0
    valid = raw > 0
    return fill_gaps(raw, valid) if fill else np.where(valid, raw, 0.0).astype(np.float32)


def evaluate_sgbm(records, max_disp: int, block: int = 5) -> dict:
    """Per-image EPE / D1 of SGBM (gaps filled) on labelled records, and its speed."""
    import time

    from ragstereo.data.dataset import load_record
    from ragstereo.tasks.metrics import StereoMeter

    meter, seconds = StereoMeter(), 0.0
    for record in records:
        sample = load_record(record)
        left = sample["left"].permute(1, 2, 0).numpy()
        right = sample["right"].permute(1, 2, 0).numpy()
        start = time.perf_counter()
        pred = sgbm_disparity(left, right, max_disp, block)
        seconds += time.perf_counter() - start
        meter.update(pred, sample["disparity"].numpy(), sample["valid"].numpy())
    res = meter.result()
    res["ms_per_pair"] = 1000 * seconds / max(len(records), 1)
    return res


def mean_disparity_baseline(train_records, test_records) -> dict:
    """EPE / D1 on ``test_records`` of predicting the mean training disparity everywhere."""
    from ragstereo.data.dataset import load_record
    from ragstereo.tasks.metrics import StereoMeter

    total, count = 0.0, 0
    for record in train_records:
        s = load_record(record)
        total += float(s["disparity"][s["valid"]].sum())
        count += int(s["valid"].sum())
    mean = total / max(count, 1)
    meter = StereoMeter()
    for record in test_records:
        s = load_record(record)
        meter.update(np.full(s["disparity"].shape, mean, np.float32), s["disparity"].numpy(), s["valid"].numpy())
    return {**meter.result(), "mean_disparity": mean}
