"""Exact ray casting of a world of planes and axis-aligned boxes into a rectified stereo pair.

World frame: X right, Y down, Z forward (metres). The left camera sits at the origin, the right
camera at (baseline, 0, 0); both look along +Z with the same pinhole intrinsics, so a point at
depth Z has disparity d = focal * baseline / Z in both views. Each view is rendered with its own
depth test, so occlusions and disocclusions are exact.

Textures are functions of the 3D surface point, not of the pixel, so a surface point has the
same colour in both views. Each texture is low-passed by the pixel's footprint on the surface
(octaves and patterns finer than the sampling rate fade to their mean), which keeps point
sampling alias-free and the two views photometrically consistent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ragstereo.data.synthetic.textures import Material, albedo, shade, sky_color


@dataclass(frozen=True)
class Camera:
    """Rectified pinhole stereo rig. ``horizon`` is the principal row as a share of the height."""

    height: int
    width: int
    focal: float
    baseline: float
    cam_height: float = 1.65
    horizon: float = 0.45

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return self.horizon * (self.height - 1)


@dataclass(frozen=True)
class Box:
    """A box [lo, hi] (metres, world frame) with one material on every face, turned by ``heading``
    radians about the vertical axis through its centre (0: axis-aligned; positive turns +z towards +x)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    material: Material
    kind: str = ""  # the object class it is labelled as (Car, Pedestrian, Pole); "" for scenery
    heading: float = 0.0

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centre, rotation R, half extents): a world point is centre + R @ local."""
        lo, hi = np.asarray(self.lo, dtype=np.float64), np.asarray(self.hi, dtype=np.float64)
        c, s = np.cos(self.heading), np.sin(self.heading)
        return (lo + hi) / 2, np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]), (hi - lo) / 2

    def corners(self) -> np.ndarray:
        """The 8 corners in the world frame."""
        centre, rotation, half = self.frame()
        local = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * half
        return centre + local @ rotation.T


@dataclass(frozen=True)
class Quad:
    """A flat rectangle at any pose: ``centre`` plus s ``axis_s`` + r ``axis_r`` for |s| <= ``half[0]``,
    |r| <= ``half[1]`` (the axes orthonormal, metres, world frame); (s, r) are its texture coordinates."""

    centre: tuple[float, float, float]
    axis_s: tuple[float, float, float]
    axis_r: tuple[float, float, float]
    half: tuple[float, float]
    material: Material

    def corners(self) -> np.ndarray:
        c, s, r = (np.asarray(x, dtype=np.float64) for x in (self.centre, self.axis_s, self.axis_r))
        return np.array([c + i * self.half[0] * s + j * self.half[1] * r for i in (-1, 1) for j in (-1, 1)])

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.axis_s, self.axis_r)


@dataclass
class World:
    """A ground plane (Y = ``ground_y``, default the camera's height) whose material depends on X,
    boxes, quads (rectangles at any pose), and a sky at infinity.

    ``ground`` lists (x_min, x_max, material) bands; the first band whose range holds X wins.
    """

    ground: list[tuple[float, float, Material]]
    boxes: list[Box] = field(default_factory=list)
    quads: list[Quad] = field(default_factory=list)
    ground_y: float | None = None
    sky: dict = field(default_factory=dict)
    light: tuple[float, float, float] = (0.4, -0.8, 0.45)
    ambient: float = 0.45
    diffuse: float = 0.6


@dataclass
class View:
    """One rendered view: RGB (H, W, 3) before styling, depth (H, W; inf for sky), sky mask."""

    image: np.ndarray
    depth: np.ndarray
    sky: np.ndarray
    surface: np.ndarray | None = None  # what each pixel sees: -1 sky, 0 ground, k + 1 box k, then the quads


def _ray_grid(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    return (u - cam.cx) / cam.focal, (v - cam.cy) / cam.focal


def _local_rays(ox: float, a: np.ndarray, b: np.ndarray, box: Box):
    """Rays o + t (a, b, 1) in the turned box's own frame: origin (3,) and directions (..., 3)."""
    centre, rotation, _ = box.frame()
    dirs = np.stack([a, b, np.ones_like(a)], axis=-1) @ rotation  # R^T d, row-wise
    return (np.array([ox, 0.0, 0.0]) - centre) @ rotation, dirs


def _intersect_turned(ox: float, a: np.ndarray, b: np.ndarray, box: Box):
    """:func:`_intersect_box` for a box with a heading: the slab test in its own frame (entry axis local)."""
    origin, dirs = _local_rays(ox, a, b, box)
    _, _, half = box.frame()
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - origin) / dirs, (half - origin) / dirs
    near, far = np.fmin(t1, t2), np.fmax(t1, t2)
    inside = np.abs(origin) <= half
    near = np.where(dirs == 0, np.where(inside, -np.inf, np.inf), near)
    far = np.where(dirs == 0, np.where(inside, np.inf, -np.inf), far)
    t_near, t_far = near.max(axis=-1), far.min(axis=-1)
    axis = near.argmax(axis=-1)
    hit = (t_near <= t_far) & (t_near > 1e-6)
    return np.where(hit, t_near, np.inf), axis


def _intersect_box(ox: float, a: np.ndarray, b: np.ndarray, box: Box):
    """Slab test for rays o + t (a, b, 1). Returns t of entry (inf on miss) and the entry axis."""
    if box.heading:
        return _intersect_turned(ox, a, b, box)
    lo, hi = box.lo, box.hi
    with np.errstate(divide="ignore", invalid="ignore"):
        tx1, tx2 = (lo[0] - ox) / a, (hi[0] - ox) / a
        ty1, ty2 = lo[1] / b, hi[1] / b
    tx_min, tx_max = np.fmin(tx1, tx2), np.fmax(tx1, tx2)
    ty_min, ty_max = np.fmin(ty1, ty2), np.fmax(ty1, ty2)
    # a ray parallel to a slab is inside it for all t, or never
    inside_x = (ox >= lo[0]) & (ox <= hi[0])
    inside_y = (0.0 >= lo[1]) & (0.0 <= hi[1])
    tx_min = np.where(a == 0, -np.inf if inside_x else np.inf, tx_min)
    tx_max = np.where(a == 0, np.inf if inside_x else -np.inf, tx_max)
    ty_min = np.where(b == 0, -np.inf if inside_y else np.inf, ty_min)
    ty_max = np.where(b == 0, np.inf if inside_y else -np.inf, ty_max)
    t_near = np.maximum(np.maximum(tx_min, ty_min), lo[2])
    t_far = np.minimum(np.minimum(tx_max, ty_max), hi[2])
    axis = np.where(t_near == tx_min, 0, np.where(t_near == ty_min, 1, 2))
    hit = (t_near <= t_far) & (t_near > 1e-6)
    return np.where(hit, t_near, np.inf), axis


def _intersect_quad(ox: float, a: np.ndarray, b: np.ndarray, quad: Quad):
    """Rays o + t (a, b, 1) against a quad: t (inf on a miss) and the hit's (s, r) coordinates."""
    n = quad.normal
    c = np.asarray(quad.centre, dtype=np.float64) - np.array([ox, 0.0, 0.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (c @ n) / (n[0] * a + n[1] * b + n[2])
    s = (t * a - c[0]) * quad.axis_s[0] + (t * b - c[1]) * quad.axis_s[1] + (t - c[2]) * quad.axis_s[2]
    r = (t * a - c[0]) * quad.axis_r[0] + (t * b - c[1]) * quad.axis_r[1] + (t - c[2]) * quad.axis_r[2]
    hit = np.isfinite(t) & (t > 1e-6) & (np.abs(s) <= quad.half[0]) & (np.abs(r) <= quad.half[1])
    return np.where(hit, t, np.inf), s, r


def _screen_window(shape: Box | Quad, cam: Camera, origin_x: float):
    """The pixel rectangle (row and column slices) that can see a box or quad; None if none can.

    Shapes reaching behind the image plane may project anywhere and get the whole image.
    """
    if isinstance(shape, Quad) or shape.heading:
        corners = shape.corners()
    else:
        corners = np.array([[x, y, z] for x in (shape.lo[0], shape.hi[0]) for y in (shape.lo[1], shape.hi[1])
                            for z in (shape.lo[2], shape.hi[2])])
    if corners[:, 2].max() <= 1e-6:
        return None
    if corners[:, 2].min() <= 0.05:
        return np.s_[:, :]
    us = cam.focal * (corners[:, 0] - origin_x) / corners[:, 2] + cam.cx
    vs = cam.focal * corners[:, 1] / corners[:, 2] + cam.cy
    u0, u1 = max(int(np.floor(us.min())) - 1, 0), min(int(np.ceil(us.max())) + 2, cam.width)
    v0, v1 = max(int(np.floor(vs.min())) - 1, 0), min(int(np.ceil(vs.max())) + 2, cam.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return np.s_[v0:v1, u0:u1]


def render_view(world: World, cam: Camera, origin_x: float) -> View:
    """Render the view of a camera at (origin_x, 0, 0)."""
    a, b = _ray_grid(cam)
    h, w = a.shape
    depth = np.full((h, w), np.inf)
    surface = np.full((h, w), -1, dtype=np.int64)  # -1 sky, 0 ground, k+1 box k
    axis = np.zeros((h, w), dtype=np.int64)

    with np.errstate(divide="ignore"):
        ground_y = cam.cam_height if world.ground_y is None else world.ground_y
        t_ground = np.where(b > 1e-9, ground_y / b, np.inf)
    depth = np.where(t_ground < depth, t_ground, depth)
    surface[np.isfinite(depth)] = 0
    axis[np.isfinite(depth)] = 1
    for k, box in enumerate(world.boxes):
        win = _screen_window(box, cam, origin_x)
        if win is None:
            continue
        t, ax = _intersect_box(origin_x, a[win], b[win], box)
        closer = t < depth[win]
        depth[win] = np.where(closer, t, depth[win])
        surface[win][closer] = k + 1
        axis[win][closer] = ax[closer]
    quad_hits = []
    for k, quad in enumerate(world.quads):
        win = _screen_window(quad, cam, origin_x)
        if win is None:
            quad_hits.append(None)
            continue
        t, s, r = _intersect_quad(origin_x, a[win], b[win], quad)
        closer = t < depth[win]
        depth[win] = np.where(closer, t, depth[win])
        surface[win][closer] = len(world.boxes) + k + 1
        quad_hits.append((win, s, r))

    image = np.zeros((h, w, 3))
    sky = surface < 0
    image[sky] = sky_color(a[sky], b[sky], world.sky)
    light = np.asarray(world.light, dtype=np.float64)
    light /= np.linalg.norm(light)

    ground = surface == 0
    if ground.any():
        t = depth[ground]
        px = origin_x + t * a[ground]
        fp_u, fp_v = _footprints(t, a[ground], b[ground], np.ones_like(t, dtype=np.int64), cam.focal)
        col = np.zeros((t.size, 3))
        assigned = np.zeros(t.size, dtype=bool)
        for x_min, x_max, mat in world.ground:
            sel = (~assigned) & (px >= x_min) & (px < x_max)
            if sel.any():
                col[sel] = albedo(mat, px[sel], t[sel], fp_u[sel], fp_v[sel])
                assigned |= sel
        image[ground] = shade(col, np.array([0.0, -1.0, 0.0]), light, world.ambient, world.diffuse)

    for k, box in enumerate(world.boxes):
        sel = surface == k + 1
        if not sel.any():
            continue
        t, ax = depth[sel], axis[sel]
        if box.heading:  # the hit point and ray in the box's own frame, the normal turned back
            origin, dirs = _local_rays(origin_x, a[sel], b[sel], box)
            p = origin + t[:, None] * dirs
        else:
            p = np.stack([origin_x + t * a[sel], t * b[sel], t], axis=1)
            dirs = np.stack([a[sel], b[sel], np.ones_like(t)], axis=1)
        # texture coordinates on the face hit: the two (box) axes spanning it
        u = np.where(ax == 0, p[:, 2], p[:, 0])
        v = np.where(ax == 1, p[:, 2], p[:, 1])
        fp_u, fp_v = _footprints(t, a[sel], b[sel], ax, cam.focal)  # a turned face: as the nearest axis's
        normals = np.zeros_like(p)
        normals[np.arange(t.size), ax] = -np.sign(dirs[np.arange(t.size), ax])
        if box.heading:
            normals = normals @ box.frame()[1].T
        col = albedo(box.material, u, v, fp_u, fp_v)
        image[sel] = shade(col, normals, light, world.ambient, world.diffuse)
    for k, (quad, found) in enumerate(zip(world.quads, quad_hits)):
        if found is None:
            continue
        win, s, r = found
        sel = surface[win] == len(world.boxes) + k + 1
        if sel.any():
            image[win][sel] = _shade_quad(quad, depth[win][sel], a[win][sel], b[win][sel], s[sel], r[sel], cam,
                                          light, world)
    return View(image=image, depth=depth, sky=sky, surface=surface)


def _shade_quad(quad: Quad, t, a, b, s, r, cam: Camera, light: np.ndarray, world: World) -> np.ndarray:
    """A quad's lit colour where it is seen: its texture at (s, r), filtered over the pixel's footprint
    (across the line of sight t |dir| / f, stretched by 1 / |cos| of the incidence angle), its normal
    turned to face the camera."""
    n = quad.normal
    facing = n[0] * a + n[1] * b + n[2]
    norm = np.sqrt(a * a + b * b + 1.0)
    footprint = t * norm / cam.focal / np.clip(np.abs(facing) / norm, 0.02, 1.0)
    normals = -np.sign(facing)[:, None] * n[None, :]
    return shade(albedo(quad.material, s, r, footprint, footprint), normals, light, world.ambient, world.diffuse)


def _footprints(t: np.ndarray, a: np.ndarray, b: np.ndarray, axis: np.ndarray,
                focal: float) -> tuple[np.ndarray, np.ndarray]:
    """World size of one pixel along the face's texture axes (u, v).

    Across the line of sight a pixel spans t |dir| / focal; along the depth axis lying in the
    face it is stretched by 1 / |cos| of the incidence angle. Texture u is Z on X-faces, v is Z
    on Y-faces (the ground); Z-faces face the camera and are treated as frontal.
    """
    dirs = np.stack([a, b, np.ones_like(t)], axis=-1)
    norm = np.linalg.norm(dirs, axis=-1)
    across = t * norm / focal
    cos = np.clip(np.abs(np.take_along_axis(dirs, axis[:, None], axis=1)[:, 0]) / norm, 0.02, 1.0)
    along = across / cos
    fp_u = np.where(axis == 0, along, across)
    fp_v = np.where(axis == 1, along, across)
    return fp_u, fp_v


def render_pair(world: World, cam: Camera, camera_x: float = 0.0) -> tuple[View, View]:
    """Render the left and right views of the rig whose left camera sits at (camera_x, 0, 0)."""
    return render_view(world, cam, camera_x), render_view(world, cam, camera_x + cam.baseline)


def disparity_from_depth(depth: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """d = f B / Z; sky (Z = inf) is invalid, as it is for LiDAR ground truth."""
    valid = np.isfinite(depth)
    disp = np.where(valid, cam.focal * cam.baseline / np.where(valid, depth, 1.0), 0.0)
    return disp.astype(np.float32), valid
