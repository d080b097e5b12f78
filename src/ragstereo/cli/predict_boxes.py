"""``ragstereo predict`` with a detector (run --task detection): KITTI label lines, the boxes drawn on the
left image, and a bird's-eye view."""

from __future__ import annotations

import argparse
from pathlib import Path

OUTPUTS = ("{}.txt", "{}_boxes.png", "{}_bev.png")


def box_outputs(out: Path) -> list[Path]:
    """The three files of ``--out`` (its .txt or .png suffix, if any, dropped): labels, boxes, bird's-eye view."""
    stem = out.with_suffix("") if out.suffix.lower() in (".txt", ".png") else out
    return [stem.with_name(pattern.format(stem.name)) for pattern in OUTPUTS]


def predict_boxes(api, args: argparse.Namespace) -> int:
    """Detect the pair's boxes through the P2 of ``--calib`` (a KITTI object calib file) and write them."""
    from ragstereo.data import formats
    from ragstereo.data.layouts.kitti_object import read_projection, write_labels
    from ragstereo.inference.boxes import draw_bev, draw_boxes

    if args.calib is None:
        raise ValueError("a detector needs the left camera's projection: give --calib, a KITTI object calib file "
                         "(its P2 line; the procedural object sets write one per frame)")
    if args.right is None:
        raise ValueError("--right is required: a detector reads both views")
    unused = [flag for flag, value in (("--refine", args.refine), ("--scale", args.scale), ("--strip-rows",
              args.strip_rows), ("--format", args.format), ("--focal", args.focal), ("--baseline", args.baseline))
              if value]
    if unused:
        raise ValueError(f"{', '.join(unused)}: not for a detector (it answers boxes at the pair's own size)")
    projection = read_projection(args.calib)
    labels, boxes_png, bev_png = outputs = box_outputs(args.out)
    inputs = {args.left.resolve(), args.right.resolve(), args.calib.resolve()}
    if any(path.resolve() in inputs for path in outputs):
        raise ValueError(f"--out {args.out} would overwrite an input; choose another name")
    left = formats.read_image(args.left, args.max_pixels)
    right = formats.read_image(args.right, args.max_pixels)
    boxes = api.detect(left, right, projection, scene=args.scene, bf16=args.bf16)
    write_labels(labels, boxes)
    formats.write_image(boxes_png, draw_boxes(left, boxes, projection))
    formats.write_image(bev_png, draw_bev(boxes))
    counts = ", ".join(f"{sum(b.cls == c for b in boxes)} {c}" for c in api.network.config.classes)
    print(f"wrote {labels}, {boxes_png} and {bev_png}: {len(boxes)} box{'' if len(boxes) == 1 else 'es'} ({counts}) in {left.shape[1]}x{left.shape[0]}, "
          f"{api.last.seconds * 1000:.0f} ms on {api.device}")
    return 0
