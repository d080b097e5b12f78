"""Metric depth and coloured point clouds from a disparity map and the stereo camera.

Depth z = f B / (d + doffs) for a rectified pair with focal length ``f`` (px), baseline ``B``
(metres) and the principal points' horizontal offset ``doffs`` (px; 0 for KITTI, given by
Middlebury); pixels with d + doffs <= 0 have no depth. Back-projection uses the left camera's
principal point (cx, cy). Flying pixels, the smeared points a disparity map has along depth
edges, are those whose disparity differs from one of their 4 neighbours by more than a threshold;
the point cloud leaves them out (and says how many).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragstereo.data.formats import FormatError, atomic_path


@dataclass(frozen=True)
class StereoCamera:
    focal: float            # px
    baseline: float         # metres
    doffs: float = 0.0      # px: x-offset of the right principal point from the left one
    cx: float | None = None  # px; None: the image centre
    cy: float | None = None

    def __post_init__(self):
        for name in ("focal", "baseline"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"the camera's {name} must be a positive number, got {value}")
        for name in ("doffs", "cx", "cy"):
            value = getattr(self, name)
            if value is not None and not np.isfinite(value):
                raise ValueError(f"the camera's {name} must be a finite number, got {value}")
        if not np.isfinite(np.float32(self.focal * self.baseline)):  # every depth is focal x baseline / disparity
            raise ValueError(f"the camera's focal x baseline ({self.focal:g} x {self.baseline:g}) is too large for "
                             "a depth in float32; check the units (px and metres)")


def _numbers(text: str) -> list[float]:
    return [float(v) for v in re.findall(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?", text)]


def read_calib(path: str | os.PathLike) -> StereoCamera:
    """A KITTI ``calib_cam_to_cam.txt`` (rectified P_rect_02 / P_rect_03) or a Middlebury
    ``calib.txt`` (cam0, cam1, doffs, baseline in mm)."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "no such file")
    fields = {}
    for line in path.read_text(errors="replace").splitlines():
        key, sep, value = line.partition(":") if ":" in line.split("=")[0] else line.partition("=")
        if sep:
            fields[key.strip()] = value.strip()
    try:
        if "P_rect_02" in fields and "P_rect_03" in fields:
            p2, p3 = np.array(_numbers(fields["P_rect_02"])).reshape(3, 4), np.array(_numbers(fields["P_rect_03"])).reshape(3, 4)
            focal = p2[0, 0]
            baseline = (p2[0, 3] - p3[0, 3]) / focal  # P[0, 3] = -f * t_x of each camera
            return StereoCamera(focal, baseline, 0.0, p2[0, 2], p2[1, 2])
        if "cam0" in fields and "baseline" in fields:
            cam0 = np.array(_numbers(fields["cam0"])).reshape(3, 3)
            doffs = float(_numbers(fields.get("doffs", "0"))[0])
            return StereoCamera(cam0[0, 0], float(_numbers(fields["baseline"])[0]) / 1000.0, doffs,
                                cam0[0, 2], cam0[1, 2])
    except (ValueError, IndexError) as exc:
        raise FormatError(path, f"unreadable calibration ({exc})") from None
    raise FormatError(path, "not a KITTI calib_cam_to_cam.txt (P_rect_02, P_rect_03) or a Middlebury "
                            "calib.txt (cam0, baseline)")


def depth_from_disparity(disparity: np.ndarray, camera: StereoCamera) -> tuple[np.ndarray, np.ndarray]:
    """(depth in metres, valid mask); depth is 0 where there is none."""
    d = np.asarray(disparity, dtype=np.float64) + camera.doffs
    valid = np.isfinite(d) & (d > 0)
    depth = np.zeros(d.shape, dtype=np.float32)
    depth[valid] = camera.focal * camera.baseline / d[valid]
    return depth, valid


def flying_pixels(disparity: np.ndarray, threshold: float = 1.0) -> np.ndarray:
    """Pixels whose disparity differs from one of their 4 neighbours by more than ``threshold`` px."""
    d = np.asarray(disparity, dtype=np.float64)
    out = np.zeros(d.shape, dtype=bool)
    dx = np.abs(np.diff(d, axis=1)) > threshold
    dy = np.abs(np.diff(d, axis=0)) > threshold
    out[:, 1:] |= dx
    out[:, :-1] |= dx
    out[1:, :] |= dy
    out[:-1, :] |= dy
    return out


def point_cloud(disparity: np.ndarray, image: np.ndarray, camera: StereoCamera,
                edge_threshold: float | None = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """Back-projected points (N, 3) in metres (x right, y down, z forward), their colours (N, 3)
    uint8 from ``image`` ((H, W, 3) in [0, 1]), and how many flying pixels were dropped."""
    depth, valid = depth_from_disparity(disparity, camera)
    dropped = 0
    if edge_threshold is not None:
        flying = flying_pixels(disparity, edge_threshold) & valid
        dropped = int(flying.sum())
        valid &= ~flying
    h, w = depth.shape
    cx = camera.cx if camera.cx is not None else (w - 1) / 2
    cy = camera.cy if camera.cy is not None else (h - 1) / 2
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float64)
    points = np.stack([(u - cx) * z / camera.focal, (v - cy) * z / camera.focal, z], 1).astype(np.float32)
    colours = np.clip(np.round(np.asarray(image)[v, u] * 255), 0, 255).astype(np.uint8)
    return points, colours, dropped


def write_ply(path: str | os.PathLike, points: np.ndarray, colours: np.ndarray) -> None:
    """A binary little-endian PLY of coloured points (float32 x, y, z; uint8 red, green, blue)."""
    points = np.asarray(points, dtype="<f4")
    colours = np.asarray(colours, dtype=np.uint8)
    if points.ndim != 2 or points.shape[1] != 3 or colours.shape != points.shape:
        raise ValueError(f"points (N, 3) and colours (N, 3) expected, got {points.shape} and {colours.shape}")
    vertex = np.empty(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                          ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    for i, axis in enumerate("xyz"):
        vertex[axis] = points[:, i]
    for i, channel in enumerate(("red", "green", "blue")):
        vertex[channel] = colours[:, i]
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    with atomic_path(path) as tmp:
        tmp.write_bytes(header.encode("ascii") + vertex.tobytes())


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read back a PLY written by :func:`write_ply` (points, colours)."""
    raw = Path(path).read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    count = int(re.search(rb"element vertex (\d+)", raw[:end]).group(1))
    vertex = np.frombuffer(raw, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                                       ("blue", "u1")], count=count, offset=end)
    points = np.stack([vertex[a] for a in "xyz"], 1)
    colours = np.stack([vertex[c] for c in ("red", "green", "blue")], 1)
    return points, colours


def write_depth_and_points(depth_path: str | os.PathLike, ply_path: str | os.PathLike, disparity: np.ndarray,
                           image: np.ndarray, camera: StereoCamera, edge_threshold: float | None = 1.0) -> dict:
    """Metric depth as .npy (metres, 0 where none) and the coloured point cloud as PLY; returns the
    depth range over valid pixels (None where none), the point count and the flying pixels left out."""
    depth, valid = depth_from_disparity(disparity, camera)
    with atomic_path(depth_path) as tmp:
        np.save(tmp, depth)
    points, colours, dropped = point_cloud(disparity, image, camera, edge_threshold)
    write_ply(ply_path, points, colours)
    span = (float(depth[valid].min()), float(depth[valid].max())) if valid.any() else None
    return {"depth_range": span, "points": len(points), "flying_pixels": dropped}
