"""Learn the shirt and skin colour intervals (HSI) from one frame, and check them in a picture.

    python -m torchmocap.colors SEQ --frame K [--shirt-box x0 y0 x1 y1] [--skin-box x0 y0 x1 y1]
                                [--config BASE.yaml] [--out CONFIG.yaml] [--masks masks.png]

SEQ is a sequence folder (docs/formats.md §1; its left image of frame K is used), an image file,
or a video (``--side-by-side``: its left half). The intervals are written into a full TrackConfig
YAML (``imaging.shirt_hsi`` / ``imaging.skin_hsi`` replaced, the rest from ``--config`` or the
defaults); the masks picture shows the left image, the shirt mask and the skin mask side by side,
made by the tracker's own image line with the learned intervals (docs/formats.md §7).
"""
# Argument parsing and messages only: the learning is torchmocap.imaging.colors, the picture
# torchmocap.viz.masks, the frame reading torchmocap.sources.read_left_image.

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import cv2

from torchmocap.cli_common import USER_ERRORS, non_negative_int, run_command
from torchmocap.config import load_config, replace_path, save_config
from torchmocap.imaging import ImageLine
from torchmocap.imaging import colors as learning
from torchmocap.imaging.colors import ColorError, learn_colors
from torchmocap.sources import read_left_image
from torchmocap.viz.masks import masks_picture

__all__ = ["build_parser", "main"]


def _fmt(iv) -> str:
    return "[" + ", ".join(f"{v:g}" for v in iv) + "]"


def build_parser() -> argparse.ArgumentParser:
    doc, start = learning.__doc__ or "", "How the samples are chosen"  # the learning's description, for --help
    how = doc[doc.index(start):] if start in doc else ""
    ap = argparse.ArgumentParser(prog="python -m torchmocap.colors", description=(__doc__ or "") + "\n" + how,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("seq", metavar="SEQ", help="sequence folder, image file, or video")
    ap.add_argument("--frame", type=non_negative_int, default=0, help="frame number K (default 0)")
    ap.add_argument("--shirt-box", type=non_negative_int, nargs=4, metavar=("X0", "Y0", "X1", "Y1"), default=None,
                    help="pixels of the shirt (left image; x = column; end exclusive)")
    ap.add_argument("--skin-box", type=non_negative_int, nargs=4, metavar=("X0", "Y0", "X1", "Y1"), default=None,
                    help="pixels of skin, e.g. the face")
    ap.add_argument("--side-by-side", action="store_true", help="SEQ is a side-by-side video: use its left half")
    ap.add_argument("--config", default=None, help="base configuration (default: the defaults)")
    ap.add_argument("--out", default=None, help="write the full configuration with the learned colours here")
    ap.add_argument("--masks", default=None, help="write the picture of the masks here (PNG)")
    return ap


def main(argv=None) -> int:
    """Run the colour-learning CLI; returns the exit status (2 on bad input, with one message)."""
    args = build_parser().parse_args(argv)
    return run_command(lambda: _run(args), user_errors=(*USER_ERRORS, ColorError))


def _run(args) -> int:
    cfg = load_config(args.config)
    rgb = read_left_image(args.seq, args.frame, args.side_by_side)
    learned = learn_colors(rgb, args.shirt_box, args.skin_box, cfg.imaging)
    try:
        imaging = replace(cfg.imaging, shirt_hsi=learned.shirt_hsi, skin_hsi=learned.skin_hsi)
    except ValueError as exc:
        raise ColorError(f"the learned intervals are not valid: {exc}") from None
    # the written intervals are the subject's and the camera's: the tracker must use them
    # rather than re-learn its own from its first frame
    cfg = replace_path(replace_path(cfg, "imaging", imaging), "tracker.learn_colors", False)
    maps = ImageLine(imaging, backend="opencv")([rgb, rgb])
    shirt = maps.shirt[0, 0].numpy() > 0.5
    skin = maps.skin[0, 0].numpy() > 0.5
    print(f"shirt_hsi: {_fmt(learned.shirt_hsi)}   ({learned.shirt_how}; {int(learned.shirt_samples.sum())} "
          f"sample px; mask covers {100 * shirt.mean():.1f} % of the image)")
    print(f"skin_hsi:  {_fmt(learned.skin_hsi)}   ({learned.skin_how}; {int(learned.skin_samples.sum())} "
          f"sample px; mask covers {100 * skin.mean():.1f} % of the image)")
    if args.out:
        save_config(cfg, args.out)
        print(f"wrote {args.out} (the full configuration with tracker.learn_colors false; use it with --config)")
    else:
        print("(no --out: nothing written; put these two lines under 'imaging:' in a config file)")
    if args.masks:
        boxes = [(tuple(b), c) for b, c in ((args.shirt_box, (0, 255, 255)), (args.skin_box, (255, 0, 255)))
                 if b is not None]
        caption = f"shirt_hsi {_fmt(learned.shirt_hsi)} ({learned.shirt_how})\n" \
                  f"skin_hsi {_fmt(learned.skin_hsi)} ({learned.skin_how})"
        pic = masks_picture(rgb, shirt, skin, caption, boxes)
        Path(args.masks).parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(args.masks), pic[..., ::-1]):
            raise ColorError(f"{args.masks}: cannot write the picture (a .png name?)")
        print(f"wrote {args.masks}: left image | shirt mask | skin mask; check that they cover the "
              f"shirt and the face and hands only")
    return 0


if __name__ == "__main__":
    sys.exit(main())
