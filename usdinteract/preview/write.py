"""Image output through OpenImageIO: PNG / EXR frames, animated GIFs, text labels.

Frames arrive as linear float RGB (H, W, 3). PNG and GIF get 8-bit sRGB, EXR
keeps linear half floats. Text uses the fonts shipped inside the OpenImageIO
wheel (DroidSans*), found by name through ``ImageBufAlgo.render_text``.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..errors import UsdInteractError
from .render import linear_to_srgb

FORMATS = ("png", "exr")
_FONTS = ("DroidSansMono", "DroidSans", "")  # "" = OIIO's default font


_LUT_N = 1 << 14
_SRGB_LUT = np.round(linear_to_srgb(np.linspace(0.0, 1.0, _LUT_N)) * 255.0).astype(np.uint8)
GIF_MAX_WIDTH = 640  # palette quantization dominates GIF cost; a preview GIF need not be full size
GIF_LONG_WIDTH = 480  # width of the GIF of a long shot
GIF_MAX_FRAMES = 150  # a longer shot is a "long shot": smaller GIF, subsampled unless the range is explicit


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear float RGB -> sRGB uint8 (through a 16k-entry table: the power curve per pixel is slow)."""
    x = np.multiply(rgb, np.float32(_LUT_N - 1), dtype=np.float32)
    np.clip(x, 0, _LUT_N - 1, out=x)
    x += np.float32(0.5)
    return np.take(_SRGB_LUT, x.astype(np.uint16))  # take: ~2x faster than fancy indexing


def _check(ok: bool, what: str, path: Path, obj: object | None = None) -> None:
    if not ok:
        err = (obj.geterror() if obj is not None and hasattr(obj, "geterror") else "") or oiio.geterror()
        raise UsdInteractError(f"{what}: {err.strip() or 'OpenImageIO error'}", where=path)


def write_image(path: str | Path, rgb: np.ndarray, fmt: str | None = None, write_to: str | Path | None = None) -> Path:
    """Write one frame; ``write_to`` is the actual file to create (a temp name), ``path`` names the format."""
    path = Path(path)
    dest = Path(write_to) if write_to is not None else path
    fmt = fmt or path.suffix.lstrip(".").lower()
    h, w = rgb.shape[:2]
    if fmt == "exr":
        spec = oiio.ImageSpec(w, h, 3, "half")
        spec.attribute("compression", "zip")
        pixels = np.ascontiguousarray(rgb, dtype=np.float32)
    elif fmt in ("png", "gif", "jpg", "tif"):
        spec = oiio.ImageSpec(w, h, 3, "uint8")
        spec.attribute("oiio:ColorSpace", "sRGB")
        # level 3 and a fixed "sub" filter: ~4x faster than libpng's default (level 6, adaptive filter
        # choice per row), files ~15% larger
        spec.attribute("png:compressionLevel", 3)
        spec.attribute("png:filter", 16)  # PNG_FILTER_SUB
        pixels = to_srgb8(rgb)
    else:
        raise UsdInteractError(f"unsupported image format {fmt!r} (use {', '.join(FORMATS)})", where=path)
    out = oiio.ImageOutput.create(str(path))
    _check(out is not None, "cannot create image writer", path)
    _check(out.open(str(dest), spec), "cannot open image for writing", path, out)
    _check(out.write_image(pixels), "cannot write image", path, out)
    out.close()
    return path


def gif_plan(n_frames: int, size: tuple[int, int], exact: bool = False) -> tuple[np.ndarray, tuple[int, int], int]:
    """Which frames go into the GIF, at what size, and every how many frames (the step).

    The GIF is the frame size divided by the smallest whole factor that
    brings it to at most ``GIF_MAX_WIDTH`` px wide (a box filter: cheap and
    sharp), or ``GIF_LONG_WIDTH`` for a long shot (over ``GIF_MAX_FRAMES``
    frames). A long shot also keeps, unless ``exact`` (the user chose the
    frame range), only every ``step``-th frame so at most ``GIF_MAX_FRAMES``
    remain; the GIF's frame delay is ``step`` frames, so it still plays at
    the shot's speed. A 600-frame 1280x720 shot gives 150 frames of 426x240
    (~4 MB) instead of 600 of 640x360 (~30 MB).
    """
    w, h = size
    long_shot = n_frames > GIF_MAX_FRAMES
    k = -(-w // (GIF_LONG_WIDTH if long_shot else GIF_MAX_WIDTH))
    step = 1 if exact or not long_shot else -(-n_frames // GIF_MAX_FRAMES)
    return np.arange(0, n_frames, step), (max(1, w // k), max(1, h // k)), int(step)


class GifWriter:
    """An animated GIF written one frame at a time (OIIO multi-subimage, ``AppendSubimage``).

    ``size`` is the GIF's own size (frames of another size are resized);
    each frame shows for ``step`` frames of the shot's ``fps``.
    """

    def __init__(self, path: str | Path, size: tuple[int, int], fps: float, write_to: str | Path | None = None,
                 step: int = 1) -> None:
        self.path = Path(path)
        self._dest = str(write_to if write_to is not None else path)
        w, h = size
        self.size = (w, h)
        self._spec = oiio.ImageSpec(w, h, 3, "uint8")
        # GIF delays are centiseconds: express the rate as 100 / delay so it round-trips
        delay = max(2, int(round(100.0 * step / fps)))
        self._spec.attribute("FramesPerSecond", oiio.TypeRational, (100, delay))
        self._spec.attribute("oiio:Movie", 1)
        self._spec.attribute("oiio:LoopCount", 0)
        self._out = oiio.ImageOutput.create("x.gif")
        _check(self._out is not None, "cannot create GIF writer", self.path)
        self.frames = 0

    def append(self, rgb: np.ndarray) -> None:
        """Add a frame: linear float RGB (resized to the GIF's size) or sRGB uint8 already at that size."""
        if rgb.dtype != np.uint8:
            if rgb.shape[1] != self.size[0]:
                rgb = resize(rgb, *self.size)
            rgb = to_srgb8(rgb)
        mode = "Create" if self.frames == 0 else "AppendSubimage"
        _check(self._out.open(self._dest, self._spec, mode), "cannot open GIF", self.path, self._out)
        _check(self._out.write_image(np.ascontiguousarray(rgb)), "cannot write GIF frame", self.path, self._out)
        self.frames += 1

    def close(self) -> None:
        if self.frames:
            self._out.close()


@lru_cache(maxsize=1)
def font_name() -> str | None:
    """The first font OIIO can render with (the wheel ships DroidSans*), or None."""
    buf = oiio.ImageBuf(oiio.ImageSpec(64, 32, 1, "float"))
    for name in _FONTS:
        if oiio.ImageBufAlgo.render_text(buf, 2, 24, "Ag", 16, name, (1.0,)):
            return name
    oiio.geterror()  # clear
    return None


def text_mask(text: str, size: int) -> np.ndarray:
    """(h, w) coverage in [0, 1] of ``text`` rendered at ``size`` pixels (empty when no font)."""
    font = font_name()
    if font is None or not text:
        return np.zeros((0, 0), dtype=np.float32)
    roi = oiio.ImageBufAlgo.text_size(text, size, font)
    w = max(1, roi.xend - roi.xbegin + 4)
    h = max(1, int(size * 1.35))
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, 1, "float"))
    oiio.ImageBufAlgo.render_text(buf, 2 - roi.xbegin, int(size * 1.05), text, size, font, (1.0,))
    return np.asarray(buf.get_pixels(oiio.FLOAT)).reshape(h, w)


def draw_label(rgb: np.ndarray, text: str, x: int, y: int, size: int = 16,
               color: tuple[float, float, float] = (1.0, 1.0, 1.0), backdrop: float = 0.55,
               max_width: int | None = None) -> None:
    """Composite ``text`` at top-left (x, y) over a translucent dark box, in place (cut at ``max_width``)."""
    mask = text_mask(text, size)
    if mask.size == 0:
        return
    if max_width is not None:
        mask = mask[:, :max_width]
    H, W = rgb.shape[:2]
    pad = max(2, size // 5)
    x0, y0 = max(0, x - pad), max(0, y - pad)
    x1, y1 = min(W, x + mask.shape[1] + pad), min(H, y + mask.shape[0] + pad)
    if x1 <= x0 or y1 <= y0:
        return
    rgb[y0:y1, x0:x1] *= 1.0 - backdrop
    mh, mw = min(mask.shape[0], H - y), min(mask.shape[1], W - x)
    if mh <= 0 or mw <= 0:
        return
    m = mask[:mh, :mw, None]
    region = rgb[y:y + mh, x:x + mw]
    region[...] = region * (1 - m) + np.asarray(color, dtype=np.float32) * m


def _box_reduce(rgb: np.ndarray, k: int) -> np.ndarray:
    """Average k x k blocks (the image must divide by k)."""
    h, w = rgb.shape[0] // k, rgb.shape[1] // k
    acc = np.zeros((h, w, 3), dtype=np.float32)
    for dy in range(k):
        for dx in range(k):
            acc += rgb[dy::k, dx::k, :3]
    return acc * np.float32(1.0 / (k * k))


def resize(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """Filtered resize of a float RGB image: box averages by whole factors, then OIIO ``ImageBufAlgo.resize``.

    A whole-factor reduction is a box average (exact, ~10x cheaper than OIIO's
    filter); a larger reduction by another factor first box-averages by its
    whole part (the image cut to a multiple of it, at most k - 1 edge pixels),
    so OIIO only filters the last step of less than 2x.
    """
    h, w = rgb.shape[:2]
    if w % width == 0 and h % height == 0 and w // width == h // height:
        return _box_reduce(rgb, w // width)
    k = min(w // width, h // height)
    if k >= 2:
        y0, x0 = (h % k) // 2, (w % k) // 2
        rgb = _box_reduce(rgb[y0:y0 + h - h % k, x0:x0 + w - w % k], k)
        if rgb.shape[:2] == (height, width):
            return rgb
    src = oiio.ImageBuf(np.ascontiguousarray(rgb[..., :3], dtype=np.float32))
    # triangle: smooth enough for thumbnails, ~5x faster than the default lanczos
    dst = oiio.ImageBufAlgo.resize(src, filtername="triangle", roi=oiio.ROI(0, width, 0, height, 0, 1, 0, 3))
    return np.asarray(dst.get_pixels(oiio.FLOAT)).reshape(height, width, 3)


def read_image(path: str | Path) -> np.ndarray:
    """(H, W, C) float pixels of the first subimage, as stored (no colour conversion)."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise UsdInteractError(f"cannot read image: {oiio.geterror()}", where=path)
    px = inp.read_image(oiio.FLOAT)
    inp.close()
    return np.asarray(px)


def count_subimages(path: str | Path) -> int:
    """Number of subimages (GIF frames) in an image file."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise UsdInteractError(f"cannot read image: {oiio.geterror()}", where=path)
    n = 0
    while inp.seek_subimage(n, 0):
        n += 1
    inp.close()
    return n
