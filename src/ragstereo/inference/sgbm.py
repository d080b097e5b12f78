"""Classical references: OpenCV StereoSGBM, and the constant mean-disparity predictor.

OpenCV (``opencv-python-headless``) is one of ragstereo's dependencies: predict's polish runs SGBM too.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


def _cv2():
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise RuntimeError("OpenCV is needed for SGBM: pip install opencv-python-headless") from exc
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
MODES = {"3way": "STEREO_SGBM_MODE_SGBM_3WAY", "sgbm": "STEREO_SGBM_MODE_SGBM", "hh": "STEREO_SGBM_MODE_HH"}


def check_block(block: int) -> int:
    """``block`` where SGBM can use it (odd, 1-51); else a ValueError."""
    if isinstance(block, bool) or not isinstance(block, int) or block not in BLOCKS:
        raise ValueError(f"the SGBM block size must be odd, from 1 to 51 px, got {block!r}")
    return block


@dataclass(frozen=True)
class SgbmSettings:
    """OpenCV StereoSGBM's settings. The smoothness penalties scale as OpenCV documents them:
    ``P1 = p1 * channels * block**2`` and ``P2 = p2 * channels * block**2``.

    The defaults are OpenCV's documented penalties (8 and 32) with a 5 x 5 block in 3-way mode,
    chosen on no pair. ``benchmarks/bench_sgbm.py`` grid-searches the settings on the procedural
    benchmark's training pairs: those prefer 2-8x stronger smoothing (p1 16, p2 128-256), which
    costs 22-49 % on the real Motorcycle pair, so the tuned settings are not the default (docs/results.md, "A fair
    classical row")."""

    block: int = 5
    p1: float = 8.0
    p2: float = 32.0
    colour: bool = False        # match the RGB images (OpenCV sums the channels' costs) rather than grey
    uniqueness: int = 10        # percent margin of the best cost over the second best
    speckle_window: int = 100   # connected regions smaller than this many pixels are invalidated (0: off)
    speckle_range: int = 2      # disparity variation inside one such region
    disp12: int = 1             # left-right consistency tolerance in pixels (-1: off)
    mode: str = "3way"
    pad_left: bool = True       # pad the views' left edge by the range, so OpenCV's unmatched band is matched

    def __post_init__(self):
        check_block(self.block)
        if self.mode not in MODES:
            raise ValueError(f"SGBM mode must be one of {tuple(MODES)}, got {self.mode!r}")
        if not (0 < self.p1 < self.p2):
            raise ValueError(f"SGBM needs 0 < p1 < p2, got p1 {self.p1}, p2 {self.p2}")


def sgbm_disparity(left: np.ndarray, right: np.ndarray, max_disp: int | None = None, block: int | None = None,
                   fill: bool = True, settings: SgbmSettings | None = None) -> np.ndarray:
    """Disparity (H, W) of a float RGB pair in [0, 1] by semi-global block matching.

    The range searched is ``max_disp`` rounded up to 16, by default a quarter of the width (with
    the padding below a wider range costs next to nothing: Motorcycle at full size 1.29 px at 64,
    128 and 192). ``block`` (odd, 1-51) overrides the settings' block. OpenCV leaves a band as wide
    as the range at the left edge unmatched; with ``pad_left`` both views are padded there first
    (edge pixels repeated), so that band is matched against what the right view has. Invalid
    matches (occlusions, failed uniqueness checks) are filled with :func:`fill_gaps` when
    ``fill``, so the result is dense like a learned model's; otherwise they are 0.
    """
    settings = settings or SgbmSettings()
    if block is not None:
        settings = replace(settings, block=check_block(block))
    cv2 = _cv2()
    num = int(np.ceil(max(left.shape[1] // 4 if max_disp is None else max_disp, 16) / 16) * 16)
    channels = 3 if settings.colour else 1
    pad = num if settings.pad_left else 0

    def prepared(image):
        image = np.clip(image * 255, 0, 255).astype(np.uint8)
        image = image if settings.colour else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        return cv2.copyMakeBorder(image, 0, 0, pad, 0, cv2.BORDER_REPLICATE) if pad else image

    area = channels * settings.block ** 2
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=settings.block,
                                    P1=int(round(settings.p1 * area)), P2=int(round(settings.p2 * area)),
                                    disp12MaxDiff=settings.disp12, uniquenessRatio=settings.uniqueness,
                                    speckleWindowSize=settings.speckle_window, speckleRange=settings.speckle_range,
                                    mode=getattr(cv2, MODES[settings.mode]))
    raw = matcher.compute(prepared(left), prepared(right))[:, pad:].astype(np.float32) / 16.0
    valid = raw > 0
    if pad:  # a match that lands in the padding has no partner in the right view: a gap, filled below
        valid &= np.arange(raw.shape[1])[None, :] - raw >= 0
    return fill_gaps(raw, valid) if fill else np.where(valid, raw, 0.0).astype(np.float32)


def evaluate_sgbm(records, max_disp: int | None = None, block: int | None = None,
                  settings: SgbmSettings | None = None, meters=()) -> dict:
    """Per-image EPE / D1 of SGBM (gaps filled) on labelled records, and its speed (``max_disp``: see
    :func:`sgbm_disparity`); each of ``meters`` (a ``BandMeter``, say) sees every answer too."""
    import time

    from ragstereo.data.dataset import load_record
    from ragstereo.tasks.metrics import StereoMeter

    meter, seconds = StereoMeter(), 0.0
    for record in records:
        sample = load_record(record)
        left = sample["left"].permute(1, 2, 0).numpy()
        right = sample["right"].permute(1, 2, 0).numpy()
        start = time.perf_counter()
        pred = sgbm_disparity(left, right, max_disp, block, settings=settings)
        seconds += time.perf_counter() - start
        for m in (meter, *meters):
            m.update(pred, sample["disparity"].numpy(), sample["valid"].numpy())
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
