"""Readers and writers for disparity maps and stereo images.

Every disparity reader returns ``(disparity, valid)``: ``disparity`` is a float32 array of shape
(H, W) in pixels of the image it belongs to (positive, left view), ``valid`` a bool array of the
same shape. Invalid pixels hold 0 in ``disparity``. Every writer is atomic: the file appears
complete or not at all (a temporary file in the same folder is renamed into place).

Bad input raises :class:`FormatError`, whose message names the file.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from ragstereo.core.files import atomic_path, file_mode, staged_directory  # noqa: F401 (the writers use them)

# Virtual KITTI 2 camera (all scenes and variants share it).
VKITTI2_FOCAL = 725.0087
VKITTI2_BASELINE = 0.532725

_PNG16_MODES = ("I;16", "I;16B", "I;16L", "I")
MAX_DISPARITY = 65536.0  # px: wider than any stereo image; a larger disparity is a broken file
# zlib level of the PNGs written here: 1 writes a 375 x 1242 disparity and its colour image in 0.035 s
# against level 6's 0.12 s (a tenth of a default predict's work), in files about 30 % larger
PNG_COMPRESS_LEVEL = 1


class FormatError(ValueError):
    """A file is missing, truncated, corrupt, or not of the expected kind."""

    def __init__(self, path: str | os.PathLike, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason


def _open_image(path: str | os.PathLike, max_pixels: int | None = None, decode: bool = True) -> Image.Image:
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "a folder, not an image file" if path.is_dir() else "no such file")
    try:
        img = Image.open(path)
        size = img.size
        if decode and (max_pixels is None or size[0] * size[1] <= max_pixels):  # from the header, before decoding
            img.load()
    except UnidentifiedImageError as exc:
        raise FormatError(path, "not an image file (corrupt or unknown format)") from exc
    except Image.DecompressionBombError as exc:
        raise FormatError(path, f"image too large to decode safely ({exc})") from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise FormatError(path, f"cannot decode image ({exc})") from exc
    if max_pixels is not None and size[0] * size[1] > max_pixels:
        raise FormatError(path, f"{size[0]} x {size[1]} = {size[0] * size[1]:,} pixels, more than --max-pixels "
                                f"{max_pixels}")
    return img


# ----------------------------------------------------------------------------------------------
# Stereo images


def image_size(path: str | os.PathLike, max_pixels: int | None = None) -> tuple[int, int]:
    """(width, height) of an image file, read from its header (the errors of :func:`read_image`)."""
    return _open_image(path, max_pixels, decode=False).size


def read_image(path: str | os.PathLike, max_pixels: int | None = None) -> np.ndarray:
    """Read a PNG/JPEG colour image as float32 (H, W, 3) in [0, 1]; one of more than ``max_pixels``
    pixels (by its header) is refused before it is decoded."""
    img = _open_image(path, max_pixels)
    if img.mode in _PNG16_MODES:
        arr = np.asarray(img, dtype=np.float32) / 65535.0
        return np.repeat(arr[..., None], 3, axis=2)
    return np.asarray(img.convert("RGB"), dtype=np.float32) / 255.0


def write_png(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write a uint16 (H, W) or uint8 (H, W, 3) array as PNG, atomically, at :data:`PNG_COMPRESS_LEVEL`."""
    with atomic_path(path) as tmp:
        Image.fromarray(array).save(tmp, format="PNG", compress_level=PNG_COMPRESS_LEVEL)


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write a float (H, W, 3) image in [0, 1] as 8-bit PNG or JPEG (by suffix)."""
    arr = np.clip(np.round(np.asarray(image) * 255.0), 0, 255).astype(np.uint8)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {arr.shape}")
    with atomic_path(path) as tmp:
        fmt = "JPEG" if Path(path).suffix.lower() in (".jpg", ".jpeg") else "PNG"
        Image.fromarray(arr, "RGB").save(tmp, format=fmt, quality=95)


# ----------------------------------------------------------------------------------------------
# 16-bit PNG disparity (KITTI, DrivingStereo, KITTI-raw projected) and CityScapes


def _read_png16(path: str | os.PathLike, what: str) -> np.ndarray:
    img = _open_image(path)
    if img.mode not in _PNG16_MODES:
        raise FormatError(path, f"expected a 16-bit greyscale PNG ({what}), got mode {img.mode}")
    return np.asarray(img).astype(np.int64)


def read_kitti_disparity(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """KITTI-style uint16 PNG: d = p / 256, p = 0 invalid."""
    p = _read_png16(path, "KITTI disparity")
    valid = p > 0
    return (p / 256.0).astype(np.float32), valid


def write_kitti_disparity(path: str | os.PathLike, disparity: np.ndarray,
                          valid: np.ndarray | None = None) -> None:
    """Write p = round(d * 256) as uint16 PNG; invalid pixels (and d <= 0) become 0.

    Valid disparities below 1/512 px would round to the invalid code 0; they are stored as 1.
    Disparities above 65535/256 px cannot be represented and raise ``ValueError``.
    """
    d = np.asarray(disparity, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"expected an (H, W) disparity, got shape {d.shape}")
    ok = np.isfinite(d) & (d > 0)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    if np.any(d[ok] > 65535 / 256.0):
        raise ValueError("disparity above 255.996 px does not fit a KITTI PNG")
    p = np.zeros(d.shape, dtype=np.uint16)
    p[ok] = np.clip(np.round(d[ok] * 256.0), 1, 65535).astype(np.uint16)
    write_png(path, p)


def write_kitti_depth(path: str | os.PathLike, depth: np.ndarray, valid: np.ndarray | None = None) -> None:
    """Depth in metres as KITTI's depth maps store it: p = round(z * 256) as uint16 PNG, 0 invalid.

    Depths beyond 255.996 m (and sky, inf) cannot be represented and are written invalid; read it
    with ``read_disparity(path, "kitti")``, whose code is the same.
    """
    z = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(z) & (z > 0) & (z <= 65535 / 256.0)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    write_kitti_disparity(path, np.where(ok, z, 0.0), ok)


def read_cityscapes_disparity(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """CityScapes uint16 PNG: d = (p - 1) / 256 for p > 0, p = 0 invalid."""
    p = _read_png16(path, "CityScapes disparity")
    valid = p > 0
    d = np.where(valid, (p - 1) / 256.0, 0.0).astype(np.float32)
    return d, valid & (d > 0)


def read_vkitti2_disparity(path: str | os.PathLike, focal: float = VKITTI2_FOCAL,
                           baseline: float = VKITTI2_BASELINE) -> tuple[np.ndarray, np.ndarray]:
    """Virtual KITTI 2 depth PNG (uint16, centimetres) to disparity d = f * B / z.

    Depth 0 is invalid. The far plane (65535 cm, sky) stays valid with its small disparity.
    """
    p = _read_png16(path, "Virtual KITTI 2 depth")
    valid = p > 0
    depth_m = np.where(valid, p / 100.0, 1.0)
    d = np.where(valid, focal * baseline / depth_m, 0.0).astype(np.float32)
    return d, valid


# ----------------------------------------------------------------------------------------------
# PFM (SceneFlow)

_PFM_HEADER = re.compile(rb"^(PF|Pf)[ \t]*\r?\n[ \t]*(\d+)[ \t]+(\d+)[ \t]*\r?\n[ \t]*(\S+)")


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Read a PFM file, grey ("Pf", (H, W)) or colour ("PF", (H, W, 3)), top row first.

    The scale's sign gives the byte order (negative = little-endian); rows are stored bottom-up.
    The header's lines may end in CR LF and carry spaces; the scale must be finite and non-zero
    and the data exactly width x height x channels floats, or the file is refused.
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "no such file")
    raw = path.read_bytes()
    match = _PFM_HEADER.match(raw[:256])
    if match is None:
        raise FormatError(path, "not a PFM file (bad header)")
    kind, width, height, scale_txt = match.groups()
    try:
        scale = float(scale_txt)
    except ValueError as exc:
        raise FormatError(path, f"bad PFM scale {scale_txt!r}") from exc
    if scale == 0 or not math.isfinite(scale):
        raise FormatError(path, f"PFM scale must be finite and non-zero, got {scale_txt.decode(errors='replace')!r}")
    channels = 3 if kind == b"PF" else 1
    w, h = int(width), int(height)
    if w == 0 or h == 0:
        raise FormatError(path, f"PFM of size {w} x {h}")
    count = w * h * channels
    start = len(raw) - 4 * count  # the data ends the file; the header ends in whitespace before it
    if start <= match.end() or raw[match.end():start].strip(b" \t\r\n") or raw[start - 1:start] not in (b"\n", b"\r"):
        newline = raw.find(b"\n", match.end())
        have = len(raw) - (newline + 1 if newline >= 0 else match.end())
        raise FormatError(path, f"PFM data is {have} bytes after the header, {4 * count} expected for "
                                f"{w} x {h} x {channels} floats")
    dtype = np.dtype("<f4" if scale < 0 else ">f4")
    arr = np.frombuffer(raw, dtype=dtype, count=count, offset=start).astype(np.float32)
    shape = (h, w, 3) if channels == 3 else (h, w)
    return np.ascontiguousarray(np.flipud(arr.reshape(shape)))


def write_pfm(path: str | os.PathLike, array: np.ndarray, little_endian: bool = True) -> None:
    """Write an (H, W) or (H, W, 3) float array as PFM (bottom row first)."""
    arr = np.asarray(array, dtype=np.float32)
    if arr.ndim == 2:
        kind = b"Pf"
    elif arr.ndim == 3 and arr.shape[2] == 3:
        kind = b"PF"
    else:
        raise ValueError(f"PFM holds (H, W) or (H, W, 3) arrays, got shape {arr.shape}")
    h, w = arr.shape[:2]
    dtype = np.dtype("<f4" if little_endian else ">f4")
    scale = b"-1.0" if little_endian else b"1.0"
    header = kind + b"\n" + f"{w} {h}".encode() + b"\n" + scale + b"\n"
    with atomic_path(path) as tmp:
        tmp.write_bytes(header + np.flipud(arr).astype(dtype).tobytes())


def _plausible(path, arr: np.ndarray, hint: str = "") -> tuple[np.ndarray, np.ndarray]:
    """(disparity, valid) of a float map whose non-finite or non-positive values are invalid; absurd values
    (above ``MAX_DISPARITY``, or a median below 1e-20 px) are a :class:`FormatError` ending in ``hint``."""
    valid = np.isfinite(arr) & (arr > 0)
    if valid.any() and arr[valid].max() > MAX_DISPARITY:
        raise FormatError(path, f"disparities up to {arr[valid].max():.3g} px, above the {MAX_DISPARITY:g} px any "
                                f"image can hold{hint}")
    if valid.any() and np.median(arr[valid]) < 1e-20:  # 12.5 px read in the other byte order is 2.6e-41
        raise FormatError(path, f"a median disparity of {np.median(arr[valid]):.3g} px{hint}")
    return np.where(valid, arr, 0.0).astype(np.float32), valid


def read_pfm_disparity(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """SceneFlow disparity PFM; non-finite or non-positive values are invalid."""
    arr = read_pfm(path)
    if arr.ndim != 2:
        raise FormatError(path, "expected a greyscale (Pf) disparity PFM, got a colour one")
    return _plausible(path, arr, " (the byte order flipped? the scale's sign gives it)")


# ----------------------------------------------------------------------------------------------
# .npy


def write_npy(path: str | os.PathLike, disparity: np.ndarray, valid: np.ndarray | None = None) -> None:
    """Write float32 disparity as .npy; invalid pixels are stored as NaN."""
    d = np.asarray(disparity, dtype=np.float32).copy()
    if valid is not None:
        d[~np.asarray(valid, dtype=bool)] = np.nan
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, d, allow_pickle=False)


def _check_npy_header(path: Path) -> None:
    """Refuse a .npy whose header promises more (or less) data than the file holds, before numpy
    allocates the array the header describes."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        try:
            version = np.lib.format.read_magic(fh)
            shape, _, dtype = (np.lib.format.read_array_header_1_0(fh) if version == (1, 0)
                               else np.lib.format.read_array_header_2_0(fh))
        except Exception as exc:  # numpy's header parser raises ValueError, SyntaxError, TokenError, ...
            raise FormatError(path, f"not a readable .npy array ({exc})") from exc
        data = size - fh.tell()
    if dtype.hasobject:
        raise FormatError(path, "a .npy of Python objects is never read (it would unpickle)")
    need = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
    if need != data:
        raise FormatError(path, f"the .npy header describes {need} bytes of {dtype} {shape}, the file holds {data}")


def read_npy_disparity(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a float (H, W) .npy disparity; NaN, inf and d <= 0 are invalid. Never unpickles."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "no such file")
    _check_npy_header(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise FormatError(path, f"not a readable .npy array ({exc})") from exc
    if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.floating):
        raise FormatError(path, f"expected a float (H, W) array, got {arr.dtype} {arr.shape}")
    return _plausible(path, arr)


# ----------------------------------------------------------------------------------------------
# Colourised disparity for people to look at (the KITTI devkit's colour map)

_KITTI_MAP = np.array([
    [0, 0, 0, 114], [0, 0, 1, 185], [1, 0, 0, 114], [1, 0, 1, 174],
    [0, 1, 0, 114], [0, 1, 1, 185], [1, 1, 0, 114], [1, 1, 1, 0],
], dtype=np.float64)


def colorize_disparity(disparity: np.ndarray, valid: np.ndarray | None = None,
                       max_disp: float | None = None) -> np.ndarray:
    """Map disparity to an RGB uint8 image (near = warm, far = dark blue, invalid = black)."""
    d = np.asarray(disparity, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0) if valid is None else np.asarray(valid, bool) & np.isfinite(d)
    if max_disp is None:
        max_disp = float(d[ok].max()) if ok.any() else 1.0
    x = np.clip(np.where(ok, d, 0.0) / max(max_disp, 1e-6), 0.0, 1.0)
    bins = _KITTI_MAP[:-1, 3]
    cum = np.concatenate([[0.0], np.cumsum(bins / bins.sum())])
    idx = np.clip(np.searchsorted(cum, x, side="right") - 1, 0, len(bins) - 1)
    w = (x - cum[idx]) / (cum[idx + 1] - cum[idx])
    rgb = (1 - w)[..., None] * _KITTI_MAP[idx, :3] + w[..., None] * _KITTI_MAP[idx + 1, :3]
    rgb[~ok] = 0.0
    return np.round(rgb * 255).astype(np.uint8)


# The KITTI devkit's error colour scale: the error relative to the D1 threshold (3 px and 5 %) in
# log2 bins from 1/16 to 16, blue (far below) to red (far above); 1 is the outlier boundary.
_ERROR_BINS = np.array([0, 1 / 16, 1 / 8, 1 / 4, 1 / 2, 1, 2, 4, 8, 16, np.inf])
_ERROR_COLOURS = np.array([[49, 54, 149], [69, 117, 180], [116, 173, 209], [171, 217, 233], [224, 243, 248],
                           [254, 224, 144], [253, 174, 97], [244, 109, 67], [215, 48, 39], [165, 0, 38]], np.uint8)


def colorize_error(pred: np.ndarray, target: np.ndarray, valid: np.ndarray, abs_threshold: float = 3.0,
                   rel_threshold: float = 0.05) -> np.ndarray:
    """RGB uint8 image of |pred - target| on the KITTI devkit's log scale: each pixel's error over the
    D1 threshold, min(e / 3 px, (e / d_true) / 5 %), binned by powers of two (>= 1: an outlier, warm);
    pixels without ground truth are black."""
    err = np.abs(np.asarray(pred, np.float64) - np.asarray(target, np.float64))
    ok = np.asarray(valid, bool) & (np.asarray(target) > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.minimum(err / abs_threshold, err / np.abs(np.asarray(target, np.float64)) / rel_threshold)
    idx = np.clip(np.searchsorted(_ERROR_BINS, np.where(ok, scaled, 0.0), side="right") - 1, 0, 9)
    rgb = _ERROR_COLOURS[idx]
    rgb[~ok] = 0
    return rgb


def write_color_disparity(path: str | os.PathLike, disparity: np.ndarray,
                          valid: np.ndarray | None = None, max_disp: float | None = None) -> None:
    """Write the colourised disparity as an 8-bit RGB PNG."""
    write_png(path, colorize_disparity(disparity, valid, max_disp))


# ----------------------------------------------------------------------------------------------
# Dispatch by name, for the layouts and the CLI

DISPARITY_READERS = {
    "kitti": read_kitti_disparity,
    "cityscapes": read_cityscapes_disparity,
    "vkitti2": read_vkitti2_disparity,
    "pfm": read_pfm_disparity,
    "npy": read_npy_disparity,
}


def read_disparity(path: str | os.PathLike, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a disparity map with the reader registered as ``kind``."""
    try:
        reader = DISPARITY_READERS[kind]
    except KeyError:
        raise ValueError(f"unknown disparity format {kind!r}; known: {sorted(DISPARITY_READERS)}")
    return reader(path)


def write_disparity(path: str | os.PathLike, disparity: np.ndarray, valid: np.ndarray | None = None,
                    fmt: str | None = None) -> None:
    """Write disparity as KITTI PNG, PFM or .npy, chosen by ``fmt`` or the file suffix."""
    fmt = (fmt or Path(path).suffix.lstrip(".")).lower()
    if fmt == "png":
        write_kitti_disparity(path, disparity, valid)
    elif fmt == "pfm":
        d = np.asarray(disparity, dtype=np.float32)
        if valid is not None:
            d = np.where(valid, d, np.inf).astype(np.float32)
        write_pfm(path, d)
    elif fmt == "npy":
        write_npy(path, disparity, valid)
    else:
        raise ValueError(f"unknown disparity output format {fmt!r}; use png, pfm or npy")
