"""Real stereo pairs that ship with a Python package, written once into the cache in their
dataset's own layout (no download): the Middlebury 2014 Motorcycle pair of scikit-image.

scikit-image's copy is the benchmark's default exposure downsampled 4x (500 x 741) with its
ground truth (+inf where unknown, up to 60 px) and the calibration its docstring gives for that
size (focal 994.978 px, principal point (311.193, 254.877) px, doffs 31.086 px, baseline
193.001 mm). Extra ``ragstereo[realdata]``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ragstereo.data import formats

MOTORCYCLE_CALIB = ("cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]\n"
                    "cam1=[994.978 0 342.279; 0 994.978 254.877; 0 0 1]\n"
                    "doffs=31.086\nbaseline=193.001\nwidth=741\nheight=500\n")


def ensure_motorcycle(root: Path) -> Path:
    """Write the Motorcycle pair into ``root/motorcycle`` (Middlebury layout) unless it is there."""
    scene = root / "motorcycle"
    if all((scene / n).is_file() for n in ("im0.png", "im1.png", "disp0.pfm", "calib.txt")):
        return root
    try:
        from skimage import data
    except ImportError:
        raise RuntimeError("the middlebury-motorcycle benchmark needs scikit-image: "
                           "pip install 'ragstereo[realdata]'") from None
    left, right, disparity = data.stereo_motorcycle()
    formats.write_image(scene / "im0.png", left.astype(np.float32) / 255.0)
    formats.write_image(scene / "im1.png", right.astype(np.float32) / 255.0)
    formats.write_pfm(scene / "disp0.pfm", np.asarray(disparity, dtype=np.float32))
    with formats.atomic_path(scene / "calib.txt") as tmp:
        tmp.write_text(MOTORCYCLE_CALIB)
    return root
