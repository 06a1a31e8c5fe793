"""A contact sheet of chessboard detections, at a scale where corners and labels can be read.

Every image is scaled to one tile width (down for large photos, up for 320 x 240 cameras)
*before* anything is drawn, so OpenCV's corner markers and the labels keep their pixel size
whatever the image size. Each tile: a white label strip (the view's name and its RMS
reprojection error, or "board not found" in red) above the image with the corners drawn in
OpenCV's colours (rows coloured from the first corner to the last; the first corner ringed and
marked 0, so the order can be compared between the two images of a pair).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

__all__ = ["Tile", "corner_sheet"]

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_STRIP_PX = 30
_GAP_PX = 6


@dataclass(frozen=True)
class Tile:
    """One view of the sheet.

    Attributes:
        image: ``[H, W]`` grey or ``[H, W, 3]`` BGR uint8.
        corners: ``[P, 2]`` pixels (row by row) in ``image``, or None (board not found).
        label: the view's name.
        error_px: its RMS reprojection error, when it was used in a fit.
    """

    image: np.ndarray
    corners: np.ndarray | None
    label: str
    error_px: float | None = None


def _fit_text(text: str, width: int, scale: float) -> str:
    """``text`` shortened from the left (with '...') so that it fits ``width`` pixels."""
    while len(text) > 4 and cv2.getTextSize(text, _FONT, scale, 1)[0][0] > width:
        text = "..." + text[4:]
    return text


def _tile(tile: Tile, pattern: tuple[int, int], width: int) -> np.ndarray:
    img = tile.image if tile.image.ndim == 3 else cv2.cvtColor(tile.image, cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    scale = width / w
    height = max(1, int(round(h * scale)))
    img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    strip = np.full((_STRIP_PX, width, 3), 255, np.uint8)
    if tile.corners is not None:
        c = ((np.asarray(tile.corners, np.float32) + 0.5) * scale - 0.5).reshape(-1, 1, 2)
        cv2.drawChessboardCorners(img, tuple(pattern), c, True)
        x0, y0 = (int(round(v)) for v in c[0, 0])
        cv2.circle(img, (x0, y0), 11, (255, 255, 255), 3, cv2.LINE_AA)
        cv2.circle(img, (x0, y0), 11, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, "0", (x0 + 13, y0 - 8), _FONT, 0.7, (255, 255, 255), 4, cv2.LINE_AA)
        cv2.putText(img, "0", (x0 + 13, y0 - 8), _FONT, 0.7, (0, 0, 0), 2, cv2.LINE_AA)
        note, colour = (f"{tile.error_px:.3f} px" if tile.error_px is not None else "found"), (0, 110, 0)
    else:
        note, colour = "board not found", (0, 0, 220)
    note_w = cv2.getTextSize(note, _FONT, 0.55, 1)[0][0]
    cv2.putText(strip, note, (width - note_w - 6, 21), _FONT, 0.55, colour, 1, cv2.LINE_AA)
    cv2.putText(strip, _fit_text(tile.label, width - note_w - 18, 0.55), (6, 21), _FONT, 0.55, (0, 0, 0), 1,
                cv2.LINE_AA)
    return np.concatenate([strip, img], axis=0)


def corner_sheet(tiles: Sequence[Tile], pattern: tuple[int, int], columns: int = 4,
                 tile_width: int = 480) -> np.ndarray:
    """``[h, w, 3]`` BGR uint8: the tiles in rows of ``columns`` (left to right, then down), each
    ``tile_width`` pixels wide, on white with a 6 px gap.

    Args:
        tiles: the views, in order (a stereo pair: left then right, so pairs sit side by side
            when ``columns`` is even).
        pattern: inner corners (columns, rows) of the board.
    """
    if not tiles:
        raise ValueError("corner_sheet: no tiles")
    drawn = [_tile(t, pattern, tile_width) for t in tiles]
    cell_h = max(d.shape[0] for d in drawn)
    columns = max(1, min(columns, len(drawn)))
    rows = -(-len(drawn) // columns)
    sheet = np.full((rows * cell_h + (rows + 1) * _GAP_PX, columns * tile_width + (columns + 1) * _GAP_PX, 3),
                    255, np.uint8)
    for k, d in enumerate(drawn):
        r, c = divmod(k, columns)
        y, x = _GAP_PX + r * (cell_h + _GAP_PX), _GAP_PX + c * (tile_width + _GAP_PX)
        sheet[y:y + d.shape[0], x:x + tile_width] = d
    return sheet
