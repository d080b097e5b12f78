"""Polish: a network's disparity refined at the pair's own resolution, SGBM's competing, by local census matching.

The network matches on a cost volume at a third of the size it runs at, so its answer is smooth: on the
Middlebury Motorcycle pair about twice SGBM's error on surfaces away from depth edges, and blurred for
about 5 px either side of them (docs/results.md, "Polishing the network's answer"). Polishing tests the
offsets ``-search .. search`` px around each pixel's answer on the full-size views:

1. a soft census of the grey views (``tanh`` of each neighbour's difference from the centre over a
   ``(2 census + 1)^2`` window: robust to the views' gain and offset, smooth for the sub-pixel fit);
2. each offset's cost (the mean census difference) aggregated by a guided filter steered by the left view
   (radius ``window``), which averages within surfaces and not across their edges (the cost-volume
   filtering of Hosni et al.);
3. the cheapest offset per pixel and a parabola through it and its two neighbours for the sub-pixel; where
   the cheapest is at the end of the search (no minimum inside it) the network's answer is kept;
4. then, where ``hops`` is set, each pixel tries the answers of the pixels ``hops`` px above, below, left and
   right of it and keeps the cheapest (PatchMatch's spatial propagation: a pixel in the blurred band of a
   depth edge takes the disparity of the surface it belongs to), and steps 1-3 run once more; ``rounds``
   times, so that an answer travels further than the largest hop;
5. pixels the right view does not see have no match to find (``occlusion``: those SGBM's uniqueness and
   left-right checks reject, "sgbm"; or those the network's or the polished answer hides by its own
   geometry): they take the farther of the nearest seen answers along their row (``fill`` "row", the KITTI
   devkit's background fill; an occluded band lies beside a nearer surface, on the far one), or (``fill``
   "hidden", the default) the nearest of the seen answers nearest to them left, right, above and below (up
   to ``fill_reach`` px along a column) under which they stay hidden: at least ``fill_margin`` px farther than
   the disparity at which a seen pixel to their right would cover them, or a match outside the right view;
   the row's fill where none is. Background seen through a gap narrower than the parallax (between a bike's
   parts) has only the nearer surface left and right of it, which would show it to the right view; the
   answer above or below the gap does not;
6. a weighted median over ``median`` px either side, each neighbour weighted by its grey level's likeness to
   the centre's, replaces the pixels that matched wrongly by their surface's answer and keeps depth edges
   where the image has them (the weighted median of Hosni et al.'s occlusion filling);
7. steps 0-6 run again from the polished answer (``passes``, SGBM's answer the same): a pixel whose first search
   started too far from its match to reach it starts the second from what its neighbours found (polishing
   twice lowered the error on 33 of the 42 tuning pairs, docs/results.md, "Polishing twice, SGBM held to the
   range asked for").

NumPy and OpenCV (for SGBM) only, so both of ``predict``'s engines (PyTorch and onnxruntime) run it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ragstereo.inference.occlusion import grown, hidden_fill, occluded_mask
from ragstereo.inference.sgbm import fill_gaps, sgbm_disparity


OCCLUSIONS = ("sgbm", "network", "polished", "none")
FILLS = ("row", "hidden")
STRIP_PIXELS = 500_000  # larger pairs are polished in strips of rows (the census alone holds 80 floats a pixel)


@dataclass(frozen=True)
class PolishSettings:
    """The polish's settings: the best ranked of those ``benchmarks/bench_polish.py`` scores on held-out synthetic
    pairs (its staged search ends one px of occlusion growth away, 0.600 against 0.584: its third stage
    chose before the median was in).
    One choice there was made with the Motorcycle pair in view: its occlusion fills leave out the polished
    answer's own geometry, which the synthetic pairs once picked (grown by 2 px) and which erased structures a
    few px thin that they lack and Motorcycle has (docs/results.md, "Polishing the network's answer").
    The "hidden" fill came after that search, ranked by ``benchmarks/bench_fill.py`` on the same tuning pairs
    with the other settings as they are, and the second pass after that (``bench_fill.py --passes 1``)."""

    sgbm: bool = True        # step 0: SGBM's answer competes with the network's per pixel
    search: int = 4          # offsets -search .. search px around the network's answer
    window: int = 9          # guided filter radius (px) that aggregates each offset's cost
    eps: float = 0.01        # guided filter regulariser (grey levels in [0, 1], squared)
    census: int = 4          # census window radius (px)
    softness: float = 0.03   # grey-level difference at which a census bit is about 3/4 decided
    hops: tuple[int, ...] = (2, 4, 8, 16)  # step 4's distances (px); () leaves it out
    hop_window: int = 7      # guided filter radius of step 4's costs
    occlusion: str = "sgbm"  # step 5's occlusions: SGBM's rejects, hidden by the network's or the polished answer, "none"
    occlusion_grow: int = 1  # the occluded pixels' mask grown by this many px
    fill: str = "hidden"     # step 5's fill: the nearest answer that keeps the pixel hidden, or the row's farther one
    fill_margin: float = 6.0  # "hidden": how many px farther than the covering disparity an answer must be
    fill_reach: int = 32     # "hidden": how far up and down a column it looks for a seen answer (px)
    rounds: int = 1          # step 4's propagation and search, repeated; 0 leaves it out as hops=() does
    median: int = 4          # step 6's weighted median radius (px); 0 leaves it out
    median_sigma: float = 0.1  # the grey-level difference at which a neighbour's weight there falls to 1/e
    passes: int = 2          # steps 0-6 run this many times, each from the one before's answer (SGBM's the same)

    @property
    def reach(self) -> int:
        """How many px away an answer's inputs lie at most: a cost reads the census window and is filtered twice
        over the window (the guided filter's two box passes); step 0 and propagation read their own window,
        propagation its hops too (SGBM answers the whole pair, so its reach is not counted); every pass reads
        that far around the one before's answer."""
        search = 2 * self.window + self.census
        reach = search + (2 * self.hop_window + self.census if self.sgbm else 0)
        reach += self.propagations * (search + 2 * self.hop_window + self.census + max(self.hops, default=0))
        if self.occlusion != "none":  # the row fill reads along rows only; "hidden" up and down columns too
            reach += self.occlusion_grow + (self.fill_reach if self.fill == "hidden" else 0)
        return (reach + self.median) * self.passes

    @property
    def needs_sgbm(self) -> bool:
        """Whether step 0 or step 5 reads SGBM's answer."""
        return self.sgbm or self.occlusion == "sgbm"

    @property
    def propagations(self) -> int:
        """How many rounds of step 4 run: ``rounds``, none without ``hops``."""
        return self.rounds if self.hops else 0

    def __post_init__(self):
        if any(not _whole(h, 1) for h in self.hops):
            raise ValueError(f"the polish's hops must be whole numbers of at least 1 px, got {self.hops!r}")
        if not isinstance(self.sgbm, bool):
            raise ValueError(f"the polish's sgbm is True or False, got {self.sgbm!r}")
        if self.occlusion not in OCCLUSIONS:
            raise ValueError(f"the polish's occlusion must be one of {OCCLUSIONS}, got {self.occlusion!r}")
        if self.fill not in FILLS:
            raise ValueError(f"the polish's fill must be one of {FILLS}, got {self.fill!r}")
        for least, names in ((0, ("occlusion_grow", "rounds", "median")),
                             (1, ("search", "window", "census", "hop_window", "fill_reach", "passes"))):
            for name in names:
                if not _whole(getattr(self, name), least):
                    raise ValueError(f"the polish's {name} must be a whole number of at least {least}, "
                                     f"got {getattr(self, name)!r}")
        if not (self.eps > 0 and self.softness > 0 and self.median_sigma > 0):
            raise ValueError(f"the polish's eps, softness and median_sigma must be positive, got {self.eps}, "
                             f"{self.softness}, {self.median_sigma}")
        if not (np.isfinite(self.fill_margin) and self.fill_margin >= 0):
            raise ValueError(f"the polish's fill_margin must be a number of px >= 0, got {self.fill_margin!r}")


def _whole(value, least: int) -> bool:
    """Whether ``value`` is an int (not a bool) of at least ``least``."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= least


def polish_settings(choice: "bool | PolishSettings") -> PolishSettings | None:
    """The settings a ``polish`` argument asks for: True the defaults, False None (no polish)."""
    if isinstance(choice, PolishSettings):
        return choice
    if not isinstance(choice, bool):
        raise ValueError(f"polish is True, False or a PolishSettings, got {choice!r}")
    return PolishSettings() if choice else None


def box_mean(x: np.ndarray, radius: int) -> np.ndarray:
    """The mean of (H, W) ``x`` over the (2 radius + 1)^2 window around each pixel, edges replicated: running
    sums down the columns, then along the rows (float32; within 1e-4 of float64 for values of order 1)."""
    k = 2 * radius + 1
    h, w = x.shape
    padded = np.pad(np.asarray(x, np.float32), radius, mode="edge")
    down = np.zeros((padded.shape[0] + 1, padded.shape[1]), np.float32)
    np.cumsum(padded, axis=0, out=down[1:])
    columns = down[k:k + h] - down[:h]
    along = np.zeros((h, padded.shape[1] + 1), np.float32)
    np.cumsum(columns, axis=1, out=along[:, 1:])
    return (along[:, k:k + w] - along[:, :w]) * np.float32(1.0 / (k * k))


class GuidedFilter:
    """He et al.'s guided filter steered by the grey (H, W) ``guide``, radius and eps fixed: the guide's
    window statistics are computed once for every source it filters."""

    def __init__(self, guide: np.ndarray, radius: int, eps: float):
        self.guide, self.radius = guide, radius
        self.mean = box_mean(guide, radius)
        self.inverse = 1.0 / (box_mean(guide * guide, radius) - self.mean * self.mean + eps)

    def __call__(self, source: np.ndarray) -> np.ndarray:
        mean_s = box_mean(source, self.radius)
        a = (box_mean(self.guide * source, self.radius) - self.mean * mean_s) * self.inverse
        b = mean_s - a * self.mean
        return box_mean(a, self.radius) * self.guide + box_mean(b, self.radius)


def guided_filter(guide: np.ndarray, source: np.ndarray, radius: int, eps: float) -> np.ndarray:
    """(H, W) ``source`` filtered by :class:`GuidedFilter` of ``guide``."""
    return GuidedFilter(guide, radius, eps)(source)


def _neighbours(radius: int) -> list[tuple[int, int]]:
    return [(dy, dx) for dy in range(2 * radius + 1) for dx in range(2 * radius + 1) if not dy == dx == radius]


def census_bits(image: np.ndarray, radius: int, softness: float) -> np.ndarray:
    """(N, H, W) soft census of the grey (H, W) ``image``: ``tanh`` of each of the N window neighbours'
    difference from the centre over ``softness`` (edges replicated)."""
    h, w = image.shape
    scaled = np.asarray(image, np.float32) * np.float32(1.0 / softness)  # as census_cost scales: the same bits
    padded = np.pad(scaled, radius, mode="edge")
    bits = np.empty((len(_neighbours(radius)), h, w), np.float32)
    for n, (dy, dx) in enumerate(_neighbours(radius)):
        np.subtract(padded[dy:dy + h, dx:dx + w], scaled, out=bits[n])
    return np.tanh(bits, out=bits)


def census_cost(left_bits: np.ndarray, grey_warped: np.ndarray, radius: int, softness: float) -> np.ndarray:
    """(H, W) mean absolute difference of the left view's soft census (:func:`census_bits`) and that of
    ``grey_warped`` (the right view read at the disparities tried)."""
    h, w = grey_warped.shape
    scaled = grey_warped * np.float32(1.0 / softness)  # differences of scaled values: one division saved each
    padded = np.pad(scaled, radius, mode="edge")
    cost, bit = np.zeros((h, w), np.float32), np.empty((h, w), np.float32)
    for n, (dy, dx) in enumerate(_neighbours(radius)):
        np.subtract(padded[dy:dy + h, dx:dx + w], scaled, out=bit)
        np.tanh(bit, out=bit)
        bit -= left_bits[n]
        cost += np.abs(bit, out=bit)
    return cost / len(left_bits)


def warp_row(image: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """(H, W) ``image`` read at the fractional ``columns`` (H, W) of each row (linear, clamped to the image)."""
    h, w = image.shape
    x = np.clip(columns, 0, w - 1)
    low = np.floor(x).astype(np.int64)
    high = np.minimum(low + 1, w - 1)
    frac = (x - low).astype(np.float32)
    rows = np.arange(h)[:, None]
    return image[rows, low] * (1 - frac) + image[rows, high] * frac


def grey(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 mean of an (H, W, 3) image, uint8 read as 0..255 and floats as 0..1."""
    return unit_image(image).mean(axis=2)


def unit_image(image: np.ndarray) -> np.ndarray:
    """An (H, W, 3) image as float32 in [0, 1], uint8 read as 0..255 and floats as they are."""
    array = np.asarray(image)
    return array.astype(np.float32) / np.float32(255.0) if array.dtype == np.uint8 else array.astype(np.float32)


class Matcher:
    """The pair's grey views with what every cost reuses: the left view's census and guided filters."""

    def __init__(self, grey_left: np.ndarray, grey_right: np.ndarray, settings: "PolishSettings"):
        self.left, self.right, self.settings = grey_left, grey_right, settings
        self.bits = census_bits(grey_left, settings.census, settings.softness)
        self.filters: dict[int, GuidedFilter] = {}
        self.columns = np.arange(grey_left.shape[1], dtype=np.float32)[None, :]

    def cost(self, disparity: np.ndarray, window: int) -> np.ndarray:
        """(H, W) cost of matching each left pixel at its ``disparity``: the soft census difference from the
        right view read there, aggregated by a guided filter of radius ``window`` steered by the left view."""
        if window not in self.filters:
            self.filters[window] = GuidedFilter(self.left, window, self.settings.eps)
        warped = warp_row(self.right, self.columns - disparity)
        return self.filters[window](census_cost(self.bits, warped, self.settings.census, self.settings.softness))


def search_around(match: Matcher, disparity: np.ndarray) -> np.ndarray:
    """Steps 1-3: the cheapest of the offsets ``-search .. search`` around ``disparity``, to a parabola's
    sub-pixel; ``disparity`` itself where the cheapest is at the end of the search."""
    search = match.settings.search
    offsets = range(-search, search + 1)
    costs = np.stack([match.cost(disparity + o, match.settings.window) for o in offsets])
    best = costs.argmin(axis=0)
    inside = (best > 0) & (best < len(offsets) - 1)
    centre = np.clip(best, 1, len(offsets) - 2)
    before, at, after = (np.take_along_axis(costs, (centre + j)[None], 0)[0] for j in (-1, 0, 1))
    curvature = before - 2 * at + after
    with np.errstate(divide="ignore", invalid="ignore"):
        sub = np.where(curvature > 1e-9, (before - after) / (2 * curvature), 0.0)
    shift = centre - search + np.clip(sub, -0.5, 0.5)
    return np.where(inside, disparity + shift, disparity).astype(np.float32)


def shifted(field: np.ndarray, step: int, axis: int) -> np.ndarray:
    """``field`` moved by ``step`` px along ``axis`` (positive: down or right), the edge repeated into the gap."""
    out = np.roll(field, step, axis)
    edge = [slice(None)] * 2
    edge[axis] = slice(0, step) if step > 0 else slice(step, None)
    source = [slice(None)] * 2
    source[axis] = slice(0, 1) if step > 0 else slice(-1, None)
    out[tuple(edge)] = field[tuple(source)]
    return out


def propagate(match: Matcher, disparity: np.ndarray) -> np.ndarray:
    """Step 4: per pixel the cheapest of its own disparity and those of the pixels ``hops`` px above, below,
    left and right of it (cost aggregated over radius ``hop_window``)."""
    candidates = [disparity] + [shifted(disparity, sign * hop, axis) for hop in match.settings.hops
                                for sign in (1, -1) for axis in (0, 1)]
    return cheapest(match, candidates, match.settings.hop_window)


def cheapest(match: Matcher, candidates: list[np.ndarray], window: int) -> np.ndarray:
    """Per pixel the one of the (H, W) ``candidates`` that matches cheapest (cost aggregated over ``window``)."""
    costs = np.stack([match.cost(c, window) for c in candidates])
    return np.take_along_axis(np.stack(candidates), costs.argmin(axis=0)[None], 0)[0]


def polish(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
           settings: PolishSettings = PolishSettings(), classical: np.ndarray | None = None,
           candidates: tuple[np.ndarray, ...] = ()) -> np.ndarray:
    """``disparity`` (H, W, px) of the pair (H, W, 3) refined by local census matching around it (the
    module's steps); the same shape, float32. ``classical``: SGBM's answer where the caller has it already
    (:func:`classical_answer` of this pair and disparity); computed here when the settings need it.
    ``candidates``: other (H, W) answers that compete per pixel in step 0 with the network's and SGBM's
    (``--refine`` passes the polished answer it adapted the network to: the adapted network's answer adds
    candidates rather than replacing the one it learned from)."""
    disparity = np.asarray(disparity, dtype=np.float32)
    candidates = tuple(np.asarray(c, dtype=np.float32) for c in candidates)
    gl, gr = grey(left), grey(right)
    if gl.shape != disparity.shape or gr.shape != gl.shape or any(c.shape != gl.shape for c in candidates):
        shapes = " / ".join(str(c.shape) for c in candidates)
        raise ValueError(f"the views {gl.shape} / {gr.shape}, the disparity {disparity.shape} and the candidates "
                         f"[{shapes}] differ in size")
    if classical is None and settings.needs_sgbm:
        classical = classical_answer(left, right, disparity)
    height, width = gl.shape
    rows = max(1, STRIP_PIXELS // width)
    if height <= rows:
        return _polish_whole(gl, gr, disparity, classical, settings, candidates)
    margin = settings.reach  # rows beyond a strip that its answers depend on: strips answer as the whole does
    out = np.empty_like(disparity)
    for top in range(0, height, rows):
        low, high = max(0, top - margin), min(height, top + rows + margin)
        part = _polish_whole(gl[low:high], gr[low:high], disparity[low:high],
                             None if classical is None else classical[low:high], settings,
                             tuple(c[low:high] for c in candidates))
        out[top:top + rows] = part[top - low:top - low + rows]
    return out


def classical_answer(left: np.ndarray, right: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """(H, W) SGBM's answer for the pair (``ragstereo sgbm``'s settings, the whole pair at once), 0 where its
    uniqueness, left-right or speckle checks reject a match or it lands outside the right view. Its range is
    1.25 times the 99.9th percentile of the network's ``disparity`` plus 8 px; SGBM searches that rounded up to
    16 px, and a match in the rounding's padding, beyond the range asked for, is rejected too: it would let
    the answer's percentile move SGBM's false matches in and out by 16 px (docs/results.md, "Polishing twice, SGBM held to the range asked for")."""
    top = float(np.percentile(disparity, 99.9))
    limit = int(np.ceil(1.25 * max(top, 0.0))) + 8
    answer = sgbm_disparity(unit_image(left), unit_image(right), limit, fill=False)
    return np.where(answer <= limit, answer, 0.0).astype(np.float32)


def _polish_whole(gl: np.ndarray, gr: np.ndarray, disparity: np.ndarray, classical: np.ndarray | None,
                  settings: PolishSettings, candidates: tuple[np.ndarray, ...] = ()) -> np.ndarray:
    match = Matcher(gl, gr, settings)
    answer = disparity
    for _ in range(settings.passes):
        answer = _one_pass(match, gl, answer, disparity, classical, settings, candidates)
    return answer


def _one_pass(match: Matcher, gl: np.ndarray, start: np.ndarray, network: np.ndarray, classical: np.ndarray | None,
              settings: PolishSettings, candidates: tuple[np.ndarray, ...]) -> np.ndarray:
    """Steps 0-6 from ``start`` (the network's answer, or the pass before's); ``network`` for its occlusions."""
    starts = [start, *([np.where(classical > 0, classical, start)] if settings.sgbm else []), *candidates]
    start = cheapest(match, starts, settings.hop_window) if len(starts) > 1 else start  # step 0
    polished = search_around(match, start)
    for _ in range(settings.propagations):
        polished = search_around(match, propagate(match, polished))
    if settings.occlusion != "none":
        if settings.occlusion == "sgbm":
            hidden = classical <= 0
        else:
            hidden = occluded_mask(network if settings.occlusion == "network" else polished)
        seen = ~grown(hidden, settings.occlusion_grow)
        row = np.where(seen.any(axis=1, keepdims=True), fill_gaps(polished, seen), polished)  # a row with
        # nothing seen (a textureless one SGBM rejects whole) keeps its answers
        polished = row if settings.fill == "row" else \
            hidden_fill(polished, seen, row, settings.fill_margin, settings.fill_reach)
    return weighted_median(polished, gl, settings.median, settings.median_sigma)


def weighted_median(field: np.ndarray, guide: np.ndarray, radius: int, sigma: float, rows: int = 64) -> np.ndarray:
    """(H, W) weighted median of ``field`` over the (2 radius + 1)^2 window around each pixel, each neighbour
    weighted by ``exp(-|its guide value - the centre's| / sigma)`` (edges replicated; ``sigma`` inf: the plain
    median). Computed ``rows`` rows at a time, so that its memory stays small on a large pair."""
    if radius == 0:
        return field
    h, w = field.shape
    k = 2 * radius + 1
    sliding = np.lib.stride_tricks.sliding_window_view
    values = sliding(np.pad(field, radius, mode="edge"), (k, k))  # (H, W, k, k) views, no copy
    grey_levels = sliding(np.pad(guide, radius, mode="edge"), (k, k))
    out = np.empty((h, w), np.float32)
    for top in range(0, h, rows):
        n = min(rows, h - top)
        window = values[top:top + n].reshape(n, w, k * k)  # the window along the last axis: sorted contiguously
        weights = np.exp(-np.abs(grey_levels[top:top + n].reshape(n, w, k * k) - guide[top:top + n, :, None]) / sigma)
        order = np.argsort(window, axis=-1)
        below = np.cumsum(np.take_along_axis(weights, order, -1), axis=-1)
        middle = (below < below[..., -1:] / 2).sum(axis=-1)  # the first value whose weights below reach half the total
        out[top:top + n] = np.take_along_axis(window, np.take_along_axis(order, middle[..., None], -1), -1)[..., 0]
    return out
