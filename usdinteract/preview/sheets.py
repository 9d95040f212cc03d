"""Contact sheets: a grid of downscaled frames with labels (shots, action libraries, patches)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .render import SKY
from .write import draw_label, resize

SHEET_BG = np.array([0.06, 0.06, 0.07], dtype=np.float32)


@dataclass(frozen=True)
class SheetLayout:
    """Geometry of a contact sheet: ``rows`` x ``columns`` tiles of ``tile`` (w, h) plus a label strip."""

    columns: int
    rows: int
    tile: tuple[int, int]
    pad: int
    label_height: int

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the whole sheet in pixels."""
        tw, th = self.tile
        return (self.pad + self.columns * (tw + self.pad),
                self.pad + self.rows * (th + self.label_height + self.pad))

    def origin(self, i: int) -> tuple[int, int]:
        """Top-left pixel (x, y) of tile ``i`` (row-major)."""
        r, c = divmod(i, self.columns)
        tw, th = self.tile
        return self.pad + c * (tw + self.pad), self.pad + r * (th + self.label_height + self.pad)


def sheet_layout(n: int, columns: int, tile: tuple[int, int], pad: int = 6, label_size: int = 13) -> SheetLayout:
    """The layout ``contact_sheet`` uses for ``n`` tiles."""
    columns = max(1, min(columns, n)) if n else max(1, columns)
    rows = max(1, -(-n // columns))
    return SheetLayout(columns, rows, tile, pad, int(label_size * 1.6) if label_size else 0)


def contact_sheet(images: Sequence[np.ndarray], labels: Sequence[str], columns: int,
                  tile_width: int = 320, label_size: int = 13, pad: int = 6) -> np.ndarray:
    """A linear RGB sheet of ``images`` (each (h, w, 3) linear) resized to ``tile_width``, labelled below.

    Tile height follows the first image's aspect ratio; images of another
    aspect are letterboxed. Reusable for any set of frames (units, patches).
    """
    if len(labels) != len(images):
        raise ValueError(f"{len(images)} images but {len(labels)} labels")
    if not images:
        raise ValueError("contact sheet of no images")
    h0, w0 = images[0].shape[:2]
    tw = int(tile_width)
    th = max(1, int(round(tw * h0 / w0)))
    lay = sheet_layout(len(images), columns, (tw, th), pad, label_size)
    W, H = lay.size
    sheet = np.empty((H, W, 3), dtype=np.float32)
    sheet[:] = SHEET_BG
    for i, (img, label) in enumerate(zip(images, labels, strict=True)):
        x, y = lay.origin(i)
        h, w = img.shape[:2]
        s = min(tw / w, th / h)
        nw, nh = max(1, int(round(w * s))), max(1, int(round(h * s)))
        tile = np.empty((th, tw, 3), dtype=np.float32)
        tile[:] = SKY
        ox, oy = (tw - nw) // 2, (th - nh) // 2
        tile[oy:oy + nh, ox:ox + nw] = resize(img[..., :3], nw, nh) if (nw, nh) != (w, h) else img[..., :3]
        sheet[y:y + th, x:x + tw] = tile
        if label_size and label:
            draw_label(sheet, label, x + 2, y + th + 3, label_size, backdrop=0.0, max_width=tw - 4)
    return sheet
