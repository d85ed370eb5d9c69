"""``labdrone template make IMAGE --corners x1,y1,...,x4,y4 --size WxH -o OUT`` (thesis Fig. 3.7-3.8).

Rectifies a photograph of a planar object (instrument panel, landing pad) into a frontal template
and writes ``OUT`` (PNG) and its sidecar ``OUT.json`` (physical size, name) that `load_template`
reads. Also runnable as ``python -m labdrone.perception.template_command make ...``.

Exit status: 0 on success, 2 on bad input (missing or unreadable image, wrong corner count,
malformed size), with a message on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from labdrone.perception.template import make_template, save_template

__all__ = ["add_arguments", "run", "main", "parse_corners", "parse_size"]


class UsageError(ValueError):
    """Bad command-line input (exit status 2)."""


def parse_corners(text: str) -> list[tuple[float, float]]:
    """``"x1,y1,x2,y2,x3,y3,x4,y4"`` (px; top-left, top-right, bottom-right, bottom-left)."""
    parts = [p for p in text.replace(";", ",").replace(" ", ",").split(",") if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"--corners must be 8 numbers x1,y1,...,x4,y4; got {text!r}") from None
    if len(values) != 8:
        raise UsageError(
            f"--corners needs 4 corners (8 numbers: top-left, top-right, bottom-right, bottom-left); "
            f"got {len(values)} numbers"
        )
    return [(values[i], values[i + 1]) for i in range(0, 8, 2)]


def parse_size(text: str) -> tuple[float, float]:
    """``"WxH"`` in metres, e.g. ``0.32x0.20``."""
    parts = text.lower().replace("*", "x").split("x")
    try:
        w, h = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"--size must be WIDTHxHEIGHT in metres (e.g. 0.32x0.20); got {text!r}") from None
    if not (w > 0.0 and h > 0.0):
        raise UsageError(f"--size must be two positive lengths in metres; got {text!r}")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``make`` action and its options to ``parser`` (the ``template`` subcommand)."""
    sub = parser.add_subparsers(dest="template_action", required=True, metavar="ACTION")
    make = sub.add_parser("make", help="rectify a photograph into a frontal template",
                          description="Rectify a photograph of a planar object into a frontal template.")
    make.add_argument("image", type=Path, metavar="IMAGE", help="photograph of the object (any format OpenCV reads)")
    make.add_argument("--corners", required=True,
                      help="x1,y1,x2,y2,x3,y3,x4,y4: the object's corners in the photograph (px), top-left, "
                           "top-right, bottom-right, bottom-left")
    make.add_argument("--size", required=True, help="physical WIDTHxHEIGHT of the object in metres, e.g. 0.32x0.20")
    make.add_argument("-o", "--output", required=True, type=Path, metavar="OUT",
                      help="output PNG (a sidecar OUT.json with the size is written beside it)")
    make.add_argument("--px-per-m", type=float, default=None,
                      help="template resolution (px/m); default: what the photograph offers, at most 800 px wide")
    make.add_argument("--name", default=None, help="object name stored with the template (default: OUT's stem)")


def run(args: argparse.Namespace) -> int:
    """Execute a parsed ``template`` command; returns the exit status."""
    if getattr(args, "template_action", None) != "make":
        print(f"labdrone template: unknown action {getattr(args, 'template_action', None)!r}; expected 'make'",
              file=sys.stderr)
        return 2
    try:
        corners = parse_corners(args.corners)
        size = parse_size(args.size)
        if not args.image.is_file():
            raise UsageError(f"image not found: {args.image}")
        photo = cv2.imread(str(args.image), cv2.IMREAD_GRAYSCALE)
        if photo is None:
            raise UsageError(f"not a readable image: {args.image}")
        h, w = photo.shape
        for i, (x, y) in enumerate(corners):
            if not (-0.5 <= x <= w - 0.5 and -0.5 <= y <= h - 0.5):
                raise UsageError(f"corner {i + 1} ({x}, {y}) is outside the {w}x{h} image")
        name = args.name or args.output.stem
        template = make_template(photo, corners, size, px_per_m=args.px_per_m, name=name)
    except (UsageError, ValueError) as exc:
        print(f"labdrone template make: {exc}", file=sys.stderr)
        return 2
    try:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        png, meta = save_template(template, args.output)
    except OSError as exc:
        print(f"labdrone template make: cannot write {args.output}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {png} ({template.width_px}x{template.height_px} px, {size[0]:g} x {size[1]:g} m) and {meta}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m labdrone.perception.template_command``)."""
    parser = argparse.ArgumentParser(prog="labdrone template", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
