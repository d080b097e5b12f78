"""Road types: random driving worlds of planes and boxes with different disparity statistics.

Each builder takes a ``numpy.random.Generator`` and returns a :class:`World` whose camera looks
down a straight road. The types differ in what lines the road and how close it stands:

- ``open-road``: a wide road through fields, few vehicles, distant hills: small disparities.
- ``city``: a canyon of tall facades close to the kerb, dense traffic and poles: large disparities
  on both sides.
- ``residential``: houses set back behind lawns, trees, cars parked along the kerb.
- ``campus``: open squares, a few large buildings far back, poles, pedestrians as thin boxes.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ragstereo.data.synthetic.render import Box, Quad, World
from ragstereo.data.synthetic.textures import Material

Rng = np.random.Generator


def _seed(rng: Rng) -> int:
    return int(rng.integers(0, 2**31 - 1))


def _jitter(rng: Rng, color, amount: float = 0.08) -> tuple[float, float, float]:
    c = np.clip(np.asarray(color) + rng.normal(0, amount, 3), 0.03, 0.97)
    return tuple(float(x) for x in c)


def _road(rng: Rng, half_width: float, lanes: int) -> Material:
    lane_w = 2 * half_width / lanes
    dashed = [-half_width + lane_w * k for k in range(1, lanes)]
    solid = [-half_width + 0.3, half_width - 0.3]
    return Material(_jitter(rng, (0.33, 0.33, 0.34), 0.03), noise_amp=0.35, noise_freq=2.0,
                    octaves=6, seed=_seed(rng), pattern="lanes",
                    params={"solid": solid, "dashed": dashed, "dash_period": float(rng.uniform(6, 12))})


def _sidewalk(rng: Rng) -> Material:
    return Material(_jitter(rng, (0.6, 0.58, 0.55), 0.05), noise_amp=0.2, noise_freq=3.0,
                    seed=_seed(rng), pattern="tiles",
                    params={"period": float(rng.uniform(0.4, 0.8)), "grout_color": (0.35, 0.34, 0.33)})


def _grass(rng: Rng) -> Material:
    return Material(_jitter(rng, (0.3, 0.5, 0.2), 0.06), noise_amp=0.45, noise_freq=1.5,
                    octaves=6, seed=_seed(rng))


def _facade(rng: Rng) -> Material:
    palette = [(0.7, 0.62, 0.5), (0.55, 0.35, 0.3), (0.75, 0.75, 0.72), (0.45, 0.47, 0.5),
               (0.8, 0.7, 0.55)]
    return Material(_jitter(rng, palette[rng.integers(len(palette))]), noise_amp=0.2,
                    noise_freq=float(rng.uniform(0.8, 2.5)), seed=_seed(rng), pattern="windows",
                    params={"period_u": float(rng.uniform(1.8, 3.5)), "period_v": float(rng.uniform(2.8, 3.6)),
                            "window_color": _jitter(rng, (0.2, 0.25, 0.32), 0.05)})


def _vehicle(rng: Rng) -> Material:
    palette = [(0.75, 0.1, 0.1), (0.1, 0.2, 0.6), (0.85, 0.85, 0.85), (0.1, 0.1, 0.1),
               (0.5, 0.5, 0.55), (0.9, 0.75, 0.1)]
    return Material(_jitter(rng, palette[rng.integers(len(palette))], 0.05), noise_amp=0.12,
                    noise_freq=4.0, seed=_seed(rng), pattern="stripes",
                    params={"along": "v", "period": 1.6, "duty": 0.25, "stripe_color": (0.12, 0.14, 0.18)})


def _plain(rng: Rng, color, amp=0.3, freq=2.0) -> Material:
    return Material(_jitter(rng, color, 0.05), noise_amp=amp, noise_freq=freq, seed=_seed(rng))


def _ground_plane(rng: Rng, half: float, walk: float | None, outer: Material) -> list:
    road = _road(rng, half, max(2, int(round(half / 1.75))))
    bands = [(-half, half, road)]
    if walk is not None:
        side = _sidewalk(rng)
        bands += [(-half - walk, -half, side), (half, half + walk, side)]
    bands.append((-np.inf, np.inf, outer))
    return bands


def _vehicles(rng: Rng, count: int, half: float, z_range, camera_x: float, parked: bool) -> list[Box]:
    boxes = []
    lane_w = 3.5
    for _ in range(count):
        z0 = float(rng.uniform(*z_range))
        if parked:
            xc = float(rng.choice([-1, 1]) * (half - 1.1))
        else:
            xc = float(rng.uniform(-half + 1.2, half - 1.2))
            if abs(xc - camera_x) < lane_w / 2 and z0 < 12:
                z0 += 12.0  # keep the ego lane clear in front of the camera
        w, hgt, length = rng.uniform(1.7, 2.1), rng.uniform(1.4, 2.6), rng.uniform(3.8, 6.0)
        boxes.append(_box(xc - w / 2, xc + w / 2, hgt, z0, z0 + length, _vehicle(rng), rng, kind="Car"))
    return boxes


def _box(x0, x1, height, z0, z1, mat, rng: Rng, cam_height: float = 1.65, lift: float = 0.0, kind: str = "") -> Box:
    """A box standing on the ground (Y = cam_height), ``height`` tall, raised by ``lift``, labelled ``kind``."""
    ground_y = cam_height - lift
    return Box((float(x0), float(ground_y - height), float(z0)), (float(x1), float(ground_y), float(z1)), mat, kind)


def _poles(rng: Rng, count: int, xs, z_range) -> list[Box]:
    boxes = []
    for _ in range(count):
        x = float(rng.choice(xs)) + float(rng.normal(0, 0.2))
        z = float(rng.uniform(*z_range))
        r = float(rng.uniform(0.08, 0.18))
        boxes.append(_box(x - r, x + r, rng.uniform(4, 8), z, z + 2 * r,
                          _plain(rng, (0.4, 0.4, 0.42), 0.2, 6.0), rng, kind="Pole"))
    return boxes


def _row(rng: Rng, side: int, x_near: float, depth_range, z_start: float, z_end: float,
         height_range, gap_range, material: Callable[[Rng], Material]) -> list[Box]:
    """Buildings along one side of the road (side = -1 left, +1 right)."""
    boxes, z = [], z_start + float(rng.uniform(-5, 5))
    while z < z_end:
        length = float(rng.uniform(6, 20))
        depth = float(rng.uniform(*depth_range))
        x0 = side * x_near
        x1 = side * (x_near + depth)
        boxes.append(_box(min(x0, x1), max(x0, x1), rng.uniform(*height_range), z, z + length,
                          material(rng), rng))
        z += length + float(rng.uniform(*gap_range))
    return boxes


def _open_road(rng: Rng, camera_x: float) -> World:
    half = float(rng.uniform(5.0, 7.5))
    world = World(ground=_ground_plane(rng, half, None, _grass(rng)))
    world.boxes += _vehicles(rng, int(rng.integers(1, 4)), half, (12, 70), camera_x, parked=False)
    for side in (-1, 1):  # distant hills and tree lines
        for _ in range(int(rng.integers(2, 4))):
            z = float(rng.uniform(80, 220))
            x0 = side * float(rng.uniform(15, 60))
            world.boxes.append(_box(min(x0, x0 + side * 80), max(x0, x0 + side * 80),
                                    rng.uniform(8, 30), z, z + 40, _plain(rng, (0.25, 0.38, 0.2), 0.5, 0.3), rng))
    world.boxes += _poles(rng, int(rng.integers(2, 6)), [-half - 1.5, half + 1.5], (8, 80))
    return world


def _city(rng: Rng, camera_x: float) -> World:
    half = float(rng.uniform(5.0, 7.0))
    walk = float(rng.uniform(2.0, 3.5))
    world = World(ground=_ground_plane(rng, half, walk, _sidewalk(rng)))
    for side in (-1, 1):
        world.boxes += _row(rng, side, half + walk, (8, 15), 0.0, 120.0, (10, 30), (0, 3), _facade)
    world.boxes += _vehicles(rng, int(rng.integers(4, 9)), half, (6, 60), camera_x, parked=False)
    world.boxes += _poles(rng, int(rng.integers(3, 8)), [-half - 0.5, half + 0.5], (5, 60))
    world.boxes.append(_box(-40, 40, 35, 130, 140, _facade(rng), rng))  # the street's far end
    return world


def _residential(rng: Rng, camera_x: float) -> World:
    half = float(rng.uniform(3.5, 5.0))
    walk = float(rng.uniform(1.5, 2.5))
    world = World(ground=_ground_plane(rng, half, walk, _grass(rng)))
    house = lambda r: _plain(r, (0.8, 0.72, 0.6), 0.25, 1.2) if r.random() < 0.4 else _facade(r)
    for side in (-1, 1):
        world.boxes += _row(rng, side, half + walk + float(rng.uniform(4, 9)), (8, 12), 0.0, 100.0,
                            (4, 8), (4, 10), house)
        for _ in range(int(rng.integers(2, 6))):  # trees: trunk and crown
            x = side * (half + walk + float(rng.uniform(0.5, 3.0)))
            z = float(rng.uniform(6, 70))
            world.boxes.append(_box(x - 0.15, x + 0.15, 2.5, z, z + 0.3, _plain(rng, (0.35, 0.25, 0.15)), rng))
            crown = float(rng.uniform(1.5, 3.0))
            world.boxes.append(_box(x - crown, x + crown, crown * 1.6, z - crown, z + crown,
                                    _plain(rng, (0.2, 0.4, 0.15), 0.6, 2.5), rng, lift=2.2))
    world.boxes += _vehicles(rng, int(rng.integers(2, 6)), half, (6, 50), camera_x, parked=True)
    return world


def _campus(rng: Rng, camera_x: float) -> World:
    half = float(rng.uniform(3.5, 5.5))
    world = World(ground=_ground_plane(rng, half, float(rng.uniform(4, 8)), _grass(rng)))
    for _ in range(int(rng.integers(3, 6))):
        side = rng.choice([-1, 1])
        x0 = side * float(rng.uniform(12, 30))
        z = float(rng.uniform(15, 90))
        world.boxes.append(_box(min(x0, x0 + side * 25), max(x0, x0 + side * 25), rng.uniform(8, 20),
                                z, z + rng.uniform(15, 40), _facade(rng), rng))
    world.boxes += _poles(rng, int(rng.integers(4, 10)), [-half - 1.0, half + 1.0, -half - 5, half + 5], (5, 60))
    for _ in range(int(rng.integers(2, 7))):  # pedestrians
        x = float(rng.choice([-1, 1]) * rng.uniform(half + 0.5, half + 6))
        z = float(rng.uniform(5, 40))
        world.boxes.append(_box(x - 0.25, x + 0.25, rng.uniform(1.5, 1.9), z, z + 0.35,
                                _plain(rng, rng.uniform(0.1, 0.8, 3), 0.3, 5.0), rng, kind="Pedestrian"))
    world.boxes += _vehicles(rng, int(rng.integers(0, 3)), half, (10, 50), camera_x, parked=True)
    return world


def _random_material(rng: Rng, size: float) -> Material:
    """Any texture: value noise from smooth to fine (relative to the object's ``size``), and half the
    time a pattern (windows, stripes, tiles) at a random scale: flat, repetitive and busy surfaces."""
    freq = float(np.exp(rng.uniform(np.log(0.5), np.log(40.0)))) / max(size, 0.05)
    color = tuple(float(c) for c in rng.uniform(0.05, 0.95, 3))
    kind = rng.choice(["none", "none", "windows", "stripes", "tiles"])
    period = float(size * rng.uniform(0.05, 0.4))
    other = tuple(float(c) for c in rng.uniform(0.05, 0.95, 3))
    params = {"windows": {"period_u": period, "period_v": period * float(rng.uniform(0.6, 1.6)),
                          "window_color": other},
              "stripes": {"along": str(rng.choice(["u", "v"])), "period": period, "duty": float(rng.uniform(0.2, 0.7)),
                          "stripe_color": other},
              "tiles": {"period": period, "gap": period * float(rng.uniform(0.05, 0.2)), "grout_color": other},
              }.get(kind, {})
    return Material(color, noise_amp=float(rng.uniform(0.05, 0.7)), noise_freq=freq,
                    octaves=int(rng.integers(3, 8)), seed=_seed(rng), pattern=None if kind == "none" else str(kind),
                    params=params)


def _flying(rng: Rng, camera_x: float) -> World:
    """Pretraining, not driving: 15-40 random boxes floating at random depths in front of a far wall,
    inverse depth uniform over 1/60 .. 1/2.5 m (so disparities cover the range roughly uniformly),
    each with its own texture; sizes are angular (share of the field of view), so near and far
    boxes cover the image alike."""
    wall_z = float(rng.uniform(70, 150))
    world = World(ground=[(-np.inf, np.inf, _random_material(rng, 4.0))])
    world.boxes.append(_box(camera_x - 400, camera_x + 400, 400, wall_z, wall_z + 1, _random_material(rng, 40.0),
                            rng, lift=-200))
    for _ in range(int(rng.integers(15, 41))):
        z, x, y, w, h = _flying_place(rng, camera_x)
        depth = float(rng.uniform(0.05, 1.0)) * max(w, h)
        mat = _random_material(rng, max(w, h))
        world.boxes.append(Box((x - w / 2, y - h / 2, z), (x + w / 2, y + h / 2, z + depth), mat))
    return world


def _flying_place(rng: Rng, camera_x: float) -> tuple[float, float, float, float, float]:
    """Depth (inverse depth uniform over 1/60 .. 1/2.5 m), centre x, y and angular width, height."""
    z = 1.0 / float(rng.uniform(1 / 60, 1 / 2.5))
    tx, ty = float(rng.uniform(-0.95, 0.95)), float(rng.uniform(-0.4, 0.45))  # direction (tan) of its centre
    w, h = (float(a) * z for a in np.exp(rng.uniform(np.log(0.03), np.log(0.5), 2)))
    return z, camera_x + tx * z, ty * z, w, h


def _flying_planes(rng: Rng, camera_x: float) -> World:
    """The flying boxes, plus what real rooms and streets have and they lack: a floor at a random
    height below the camera (0.8-2.5 m: the bottom row at 14-44 px at the cpu size; the boxes'
    floor is always 1.65 m, at most 21 px) and 4-12 flat rectangles at random poses (slanted up to 75 degrees about
    a random in-plane axis, as floors, walls and ramps are), at the boxes' depths."""
    world = _flying(rng, camera_x)
    world.ground_y = float(rng.uniform(0.8, 2.5))
    for _ in range(int(rng.integers(4, 13))):
        z, x, y, w, h = _flying_place(rng, camera_x)
        tilt, spin = np.radians(rng.uniform(-75, 75)), float(rng.uniform(0, np.pi))
        hinge = np.array([np.cos(spin), np.sin(spin), 0.0])  # the in-image-plane axis it turns about
        across = np.cross([0.0, 0.0, 1.0], hinge)
        axis_r = np.cos(tilt) * across + np.sin(tilt) * np.array([0.0, 0.0, 1.0])
        world.quads.append(Quad((x, y, z), tuple(hinge), tuple(axis_r / np.linalg.norm(axis_r)), (w / 2, h / 2),
                                _random_material(rng, max(w, h))))
    return world


ROAD_TYPES: dict[str, Callable[[Rng, float], World]] = {
    "open-road": _open_road,
    "city": _city,
    "residential": _residential,
    "campus": _campus,
    "flying": _flying,
    "flying-planes": _flying_planes,
}


def build_world(road_type: str, rng: Rng, camera_x: float = 0.0) -> World:
    """A random world of the named road type (road centred on X = 0) for a camera at ``camera_x``."""
    try:
        builder = ROAD_TYPES[road_type]
    except KeyError:
        raise ValueError(f"unknown road type {road_type!r}; known: {sorted(ROAD_TYPES)}") from None
    return builder(rng, camera_x)


HEADINGS = ((0.6, 0.0, 0.25), (0.25, math.pi, 0.25), (0.15, math.pi / 2, 0.6))  # share, mean, spread (rad)


def turn_vehicles(world: World, rng: Rng) -> None:
    """Give every car of ``world`` a heading of its own, in place: most along the road (either way, within
    about 15 degrees), some across it (turning, at junctions), each about its own centre."""
    from dataclasses import replace

    shares = [share for share, _, _ in HEADINGS]
    for k, box in enumerate(world.boxes):
        if box.kind != "Car":
            continue
        _, mean, spread = HEADINGS[int(rng.choice(len(HEADINGS), p=shares))]
        heading = math.remainder(mean + float(rng.uniform(-spread, spread)), 2 * math.pi)
        world.boxes[k] = replace(box, heading=heading)
