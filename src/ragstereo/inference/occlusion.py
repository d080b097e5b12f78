"""What the right view does not see: which left-view pixels a disparity hides, and how the polish fills them.

A left-view pixel x at disparity d lands at x - d in the right view; a pixel to its right that lands at or left of
that column is nearer and covers it, and a pixel that lands left of the right view's first column is out of
view. :func:`occluded_mask` finds the hidden pixels of a disparity field; :func:`hidden_fill` is step 5 of the
polish (:mod:`ragstereo.inference.polish`): an answer for each pixel SGBM rejects under which it stays hidden.
"""

from __future__ import annotations

import numpy as np


def _landings(disparity: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) where each ``mask`` pixel lands in the right view (x - d; inf off the mask), and the leftmost
    landing of the mask pixels to the right of each pixel in its row (inf where none is)."""
    h, w = disparity.shape
    landing = np.where(mask, np.arange(w)[None, :] - disparity, np.inf)
    leftmost = np.minimum.accumulate(landing[:, ::-1], axis=1)[:, ::-1]  # over x' >= x
    return landing, np.concatenate([leftmost[:, 1:], np.full((h, 1), np.inf)], axis=1)  # over x' > x


def covering_disparity(disparity: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(H, W) per pixel the disparity at which the ``seen`` pixels to its right in its row would hide it: a
    pixel x at disparity d lands at x - d in the right view, and a seen x' > x covers it where x' - d(x') <= x - d.
    -inf where no seen pixel lies to its right."""
    return np.arange(disparity.shape[1])[None, :] - _landings(disparity, seen)[1]


def nearest_seen(field: np.ndarray, seen: np.ndarray, axis: int, backwards: bool) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) value of ``field`` at the nearest ``seen`` pixel before each pixel along ``axis`` (after it, with
    ``backwards``), the pixel itself where seen, and how many px away it lies (NaN and inf where none is)."""
    f, s = (field, seen) if axis == 1 else (field.T, seen.T)
    if backwards:
        f, s = f[:, ::-1], s[:, ::-1]
    index = np.arange(f.shape[1])[None, :]
    last = np.maximum.accumulate(np.where(s, index, -1), axis=1)
    value = np.where(last >= 0, np.take_along_axis(f, np.maximum(last, 0), 1), np.nan)
    distance = np.where(last >= 0, index - last, np.inf)
    if backwards:
        value, distance = value[:, ::-1], distance[:, ::-1]
    return (value, distance) if axis == 1 else (value.T, distance.T)


def hidden_fill(disparity: np.ndarray, seen: np.ndarray, fallback: np.ndarray, margin: float, reach: int) -> np.ndarray:
    """Step 5's "hidden" fill: each pixel not ``seen`` takes, of the seen answers of ``disparity`` nearest to it
    left, right, above and below (those along a column up to ``reach`` px away), the nearest one under which it
    stays hidden: at least ``margin`` px farther than :func:`covering_disparity`, or matching outside the right
    view. ``fallback`` where none is, and where the pixel is seen."""
    values, distances = zip(*(nearest_seen(disparity, seen, axis, backwards) for axis in (1, 0)
                              for backwards in (False, True)))
    values, distances = np.stack(values), np.stack(distances)
    distances[2:][distances[2:] > reach] = np.inf
    bound = covering_disparity(disparity, seen) - margin
    columns = np.arange(disparity.shape[1])[None, None, :]
    keeps_hidden = np.isfinite(distances) & ((values < bound[None]) | (columns - values < 0))  # or out of view
    distances = np.where(keeps_hidden, distances, np.inf)
    nearest = np.take_along_axis(values, distances.argmin(axis=0)[None], 0)[0]
    return np.where(~seen & np.isfinite(distances.min(axis=0)), nearest, fallback).astype(np.float32)


def occluded_mask(disparity: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: left-view pixels the right view does not see at ``disparity``. A pixel is hidden when a
    pixel to its right lands within half a pixel of its own target column or left of it (a nearer surface
    in front), or when its target column is outside the right view; ``valid`` False pixels hide nothing and
    are not hidden."""
    valid = np.ones(disparity.shape, bool) if valid is None else valid
    target, beyond = _landings(disparity, valid)
    return valid & ((beyond < target + 0.5) | (target < 0))


def grown(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` dilated by a (2 radius + 1)^2 square."""
    if radius == 0:
        return mask
    k = 2 * radius + 1
    return np.lib.stride_tricks.sliding_window_view(np.pad(mask, radius), (k, k)).any(axis=(-2, -1))
