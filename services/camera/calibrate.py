"""``mobman calibrate camera``: OpenCV chessboard calibration, written where the camera bridge reads it.

From a folder of images (``--images DIR``: every .png/.jpg/.jpeg/.bmp/.tif in it) or a live
camera (``--source``, any camera bridge source: views are taken when the board is found,
``--interval`` s apart, until ``--views``). ``--board COLSxROWS`` counts the *inner* corners;
``--square`` is the edge of one square (m). Writes the OpenCV YAML the camera bridge takes
with ``--calibration`` and prints the RMS reprojection error (px) and the per-image errors.
Exit code 2 for bad options or images a calibration cannot be made from.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def parse_board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise ValueError(f"--board {text!r}: expected COLSxROWS of inner corners, e.g. 9x6") from exc
    if cols < 3 or rows < 3:
        raise ValueError(f"--board {text!r}: at least 3x3 inner corners")
    return cols, rows


def folder_images(folder: Path):
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
    for path in files:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            print(f"  {path.name}: not readable, skipped", file=sys.stderr)
            continue
        yield path.name, image


def live_images(source: str, pattern: tuple[int, int], views: int, interval: float, timeout: float):
    """Views of the board from a live camera: one every ``interval`` s in which the board is found."""
    from services.camera.bridge import CameraSettings, open_capture
    from services.camera.calibration import find_corners

    cap, _ = open_capture(CameraSettings(source=source))
    taken, last, deadline = 0, -1e9, time.monotonic() + timeout
    try:
        while taken < views and time.monotonic() < deadline:
            ok, frame = cap.read()
            if not ok or time.monotonic() - last < interval:
                continue
            if find_corners(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), pattern) is None:
                continue
            taken, last = taken + 1, time.monotonic()
            print(f"  view {taken}/{views}", flush=True)
            yield f"view-{taken:02d}", frame
    finally:
        cap.release()


def run_calibrate_camera(args: argparse.Namespace) -> int:
    from services.camera.calibration import calibrate_chessboard, save_calibration
    from services.camera.exceptions import CameraError

    try:
        pattern = parse_board(args.board)
        if not args.square > 0:
            raise ValueError(f"--square {args.square}: must be positive (m)")
        if (args.images is None) == (args.source is None):
            raise ValueError("give exactly one of --images DIR or --source CAMERA")
        if args.images is not None:
            images = folder_images(Path(args.images))
        else:
            images = live_images(args.source, pattern, args.views, args.interval, args.timeout)
        result = calibrate_chessboard(images, pattern, args.square, min_views=args.min_views, free_k3=args.free_k3)
    except (ValueError, OSError, CameraError) as exc:
        print(f"mobman calibrate camera: {exc}", file=sys.stderr)
        return 2
    cal = result.calibration
    out = Path(args.out)
    save_calibration(out, cal)
    K = cal.K
    print(f"board {pattern[0]}x{pattern[1]} found in {len(result.used)} of "
          f"{len(result.used) + len(result.rejected)} images ({cal.width}x{cal.height})")
    for name, err in zip(result.used, result.per_image_error):
        print(f"  {name}: {err:.3f} px")
    for name in result.rejected:
        print(f"  {name}: no board")
    print(f"fx {K[0, 0]:.2f}  fy {K[1, 1]:.2f}  cx {K[0, 2]:.2f}  cy {K[1, 2]:.2f} px; "
          f"distortion {' '.join(f'{d:+.4f}' for d in cal.dist)}")
    print(f"reprojection error (RMS): {cal.rms:.3f} px")
    print(f"written to {out}  (camera bridge: --calibration {out})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mobman calibrate", description="calibrate a device (camera: OpenCV chessboard)")
    sub = p.add_subparsers(dest="device", metavar="DEVICE", required=True)
    cam = sub.add_parser("camera", help="chessboard calibration of the wrist camera", description=__doc__,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    cam.add_argument("--images", help="folder of chessboard images")
    cam.add_argument("--source", help="live camera: device index, firewire:N, pipeline, sequence or file")
    cam.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    cam.add_argument("--square", type=float, default=0.025, help="square edge, m (default 0.025)")
    cam.add_argument("--out", default="camera.yaml", help="calibration file to write (default camera.yaml)")
    cam.add_argument("--min-views", type=int, default=5, help="images with the board needed (default 5)")
    cam.add_argument("--free-k3", action="store_true", help="estimate k3 too (wide-angle lenses; default: k3 = 0)")
    cam.add_argument("--views", type=int, default=15, help="live: views to take (default 15)")
    cam.add_argument("--interval", type=float, default=1.0, help="live: s between views (default 1)")
    cam.add_argument("--timeout", type=float, default=120.0, help="live: give up after this many s")
    cam.set_defaults(func=run_calibrate_camera)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
