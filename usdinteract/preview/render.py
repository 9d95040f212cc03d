"""A numpy software renderer for capsule characters over a gridded ground.

Each capsule is ray-cast only over the pixels of its projected bounding box;
capsules with similar box sizes are batched into one (n, h, w) array so the
work is vectorized over pixels *and* capsules. Fragments from all batches are
resolved with a z-buffer (``np.minimum.at``), then the visible pixels are
shaded once: Lambert from a directional light plus ambient, with a darkened
silhouette outline so overlapping limbs stay readable. Colours are linear;
conversion to sRGB happens at output.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from .camera import Camera

# sRGB palette: saturated, well separated hues so characters stay apart in a crowd.
_PALETTE_SRGB = np.array([
    (231, 76, 60), (52, 132, 228), (88, 196, 72), (241, 183, 36), (163, 92, 220), (28, 196, 196),
    (240, 112, 182), (160, 210, 30), (242, 128, 30), (92, 96, 230), (24, 160, 112), (200, 40, 110),
], dtype=np.float64) / 255.0

LIGHT_DIR = np.array([0.45, 0.8, 0.4]) / np.linalg.norm([0.45, 0.8, 0.4])  # towards the light, world
AMBIENT = 0.32
DIFFUSE = 0.78
SKY = np.array([0.16, 0.18, 0.22])
GROUND = np.array([0.30, 0.30, 0.30])
GRID_MINOR = np.array([0.42, 0.42, 0.42])
GRID_MAJOR = np.array([0.55, 0.55, 0.55])
_SIZES = np.array([4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024, 1536, 2048, 4096])
_CHUNK = 1 << 19  # elements per batch array: keeps temporaries in cache-friendly sizes


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1 / 2.4) - 0.055).astype(np.float32)


def character_colors(n: int, linear: bool = False) -> np.ndarray:
    """(n, 3) distinct character colours in [0, 1], sRGB unless ``linear``.

    The first 12 are a fixed palette; later ones step the hue by the golden
    ratio at alternating value levels (deterministic).
    """
    cols = [_PALETTE_SRGB[i] for i in range(min(n, len(_PALETTE_SRGB)))]
    for i in range(len(cols), n):
        h = (0.07 + i * 0.618033988749895) % 1.0
        v = (0.92, 0.75, 0.6)[i % 3]
        cols.append(np.array(colorsys.hsv_to_rgb(h, 0.75, v)))
    out = np.array(cols, dtype=np.float64).reshape(n, 3)
    return srgb_to_linear(out) if linear else out


@dataclass
class Capsules:
    """World-space capsules: segment ends ``a``/``b`` (N, 3), ``radius`` (N,), owner ``owner`` (N,)."""

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    owner: np.ndarray


@dataclass
class Shadows:
    """Contact-shadow blobs on the ground: centres (M, 2) as (x, z), radius (M,), strength (M,)."""

    xz: np.ndarray
    radius: np.ndarray
    strength: np.ndarray


@dataclass
class FrameBuffers:
    """Render result: linear RGB (H, W, 3), owner id per pixel (-1 = none), distance (inf = none)."""

    rgb: np.ndarray
    owner: np.ndarray
    depth: np.ndarray


def _pixel_rays(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera-space ray origin and unit direction per pixel, (H, W, 3) each."""
    cols = (np.arange(cam.width) + 0.5 - cam.width / 2) / cam.scale
    rows = (cam.height / 2 - (np.arange(cam.height) + 0.5)) / cam.scale
    x, y = np.meshgrid(cols, rows)
    if cam.ortho:
        ro = np.stack([x, y, np.zeros_like(x)], axis=-1)
        rd = np.broadcast_to(np.array([0.0, 0.0, -1.0]), ro.shape)
        return ro, rd
    rd = np.stack([x, y, -np.ones_like(x)], axis=-1)
    rd /= np.linalg.norm(rd, axis=-1, keepdims=True)
    return np.zeros_like(rd), rd


class GroundCache:
    """Ground + sky background of a camera, reused while the camera does not move."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._val: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def get(self, cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        key = (cam.width, cam.height, cam.ortho, cam.scale, tuple(cam.eye), tuple(cam.rotation.ravel()))
        if key != self._key:
            self._key, self._val = key, _ground(cam)
        assert self._val is not None
        return self._val


def _ground(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Background RGB (H, W, 3) float32, ground hit x, z and distance (H, W) (nan off the ground)."""
    ro, rd = _pixel_rays(cam)
    rw = rd @ cam.rotation  # camera -> world directions
    ow = ro @ cam.rotation + cam.eye
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(rw[..., 1] < -1e-6, -ow[..., 1] / rw[..., 1], np.nan)
    gx = ow[..., 0] + t * rw[..., 0]
    gz = ow[..., 2] + t * rw[..., 2]
    on = np.isfinite(t)
    # metres covered by one pixel there, to keep grid lines about a pixel wide at any distance
    foot = np.where(on, (t / cam.scale if not cam.ortho else 1.0 / cam.scale) / np.maximum(-rw[..., 1], 0.15), 1.0)

    def lines(step: float, width_px: float) -> np.ndarray:
        dx = np.abs((gx / step + 0.5) % 1.0 - 0.5) * step
        dz = np.abs((gz / step + 0.5) % 1.0 - 0.5) * step
        d = np.minimum(dx, dz) / foot
        return np.clip(1.0 - d / width_px, 0.0, 1.0)

    with np.errstate(invalid="ignore"):
        minor = np.nan_to_num(lines(1.0, 0.9))
        major = np.nan_to_num(lines(5.0, 1.4))
    # fade the grid where it is too fine to read, towards the horizon
    fade = np.clip(1.5 - foot / 0.04, 0.0, 1.0)
    col = GROUND + (minor * fade)[..., None] * (GRID_MINOR - GROUND)
    col = col + (major * fade)[..., None] * (GRID_MAJOR - col)
    horizon = np.clip(1.0 - np.exp(-np.nan_to_num(t, nan=0.0) / 60.0), 0.0, 1.0)[..., None]
    col = col * (1 - horizon) + SKY * horizon
    sky = SKY * (0.8 + 0.4 * np.clip(rw[..., 1:2], 0, 1))
    rgb = np.where(on[..., None], col, sky).astype(np.float32)
    return rgb, gx.astype(np.float32), gz.astype(np.float32), foot.astype(np.float32)


def _apply_shadows(rgb: np.ndarray, cam: Camera, gx: np.ndarray, gz: np.ndarray, shadows: Shadows) -> None:
    """Darken the ground under each blob, only within its projected box."""
    if len(shadows.radius) == 0:
        return
    ext = 2.0 * shadows.radius
    cx, cz = shadows.xz[:, 0], shadows.xz[:, 1]
    corners = np.stack([
        np.stack([cx + sx * ext, np.zeros_like(cx), cz + sz * ext], axis=-1)
        for sx in (-1, 1) for sz in (-1, 1)
    ], axis=1)  # (M, 4, 3)
    uv, depth = cam.project(corners)
    lo = np.floor(uv.min(axis=1)).astype(np.int64)
    hi = np.ceil(uv.max(axis=1)).astype(np.int64) + 1
    lo = np.clip(lo, 0, [cam.width, cam.height])
    hi = np.clip(hi, 0, [cam.width, cam.height])
    ok = (depth > 0).all(axis=1) & (hi[:, 0] > lo[:, 0]) & (hi[:, 1] > lo[:, 1])
    inv_r2 = 1.0 / shadows.radius**2
    for m in np.flatnonzero(ok):
        (x0, y0), (x1, y1) = lo[m], hi[m]
        d2 = (gx[y0:y1, x0:x1] - cx[m]) ** 2 + (gz[y0:y1, x0:x1] - cz[m]) ** 2
        k = 1.0 - shadows.strength[m] * np.exp(-d2 * inv_r2[m])
        rgb[y0:y1, x0:x1] *= np.nan_to_num(k, nan=1.0)[..., None].astype(np.float32)


def _screen_boxes(cam: Camera, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Conservative pixel boxes [lo, hi) of capsules from the corners of their end-sphere cubes."""
    offs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    pts = np.concatenate([a[:, None] + offs * r[:, None, None], b[:, None] + offs * r[:, None, None]], axis=1)
    uv, depth = cam.project_camera(pts)
    lo = np.floor(uv.min(axis=1)).astype(np.int64)
    hi = np.floor(uv.max(axis=1)).astype(np.int64) + 2
    front = (depth > cam.near).all(axis=1)  # a capsule crossing the camera plane is dropped, not mis-boxed
    lo = np.clip(lo, 0, [cam.width, cam.height])
    hi = np.clip(hi, 0, [cam.width, cam.height])
    ok = front & (hi[:, 0] > lo[:, 0]) & (hi[:, 1] > lo[:, 1])
    return lo, hi, ok


def _cast_batch(cam: Camera, a: np.ndarray, b: np.ndarray, r: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                bh: int, bw: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-capsule hits for n capsules over (bh, bw) boxes at ``lo``; returns (pixel, t, index) of hits.

    Camera space, float32. The ray origin is moved to ``t0`` near each capsule
    first so the quadratic works on small numbers (no cancellation far away).
    """
    n = len(a)
    f32 = np.float32
    cols = lo[:, 0:1] + np.arange(bw)  # (n, bw)
    rows = lo[:, 1:2] + np.arange(bh)  # (n, bh)
    colmask = cols < hi[:, 0:1]
    rowmask = rows < hi[:, 1:2]
    x = ((cols + 0.5 - cam.width / 2) / cam.scale).astype(f32)[:, None, :]
    y = ((cam.height / 2 - (rows + 0.5)) / cam.scale).astype(f32)[:, :, None]
    c = ((a + b) / 2)
    t0 = np.maximum(np.linalg.norm(c, axis=1) - np.linalg.norm(b - a, axis=1) / 2 - r, 0.0) if not cam.ortho \
        else np.maximum(-c[:, 2] - np.linalg.norm(b - a, axis=1) / 2 - r, 0.0)
    A = a.astype(f32)
    ba = (b - a).astype(f32)
    t0f = t0.astype(f32)[:, None, None]

    def col(v: np.ndarray, k: int) -> np.ndarray:
        return v[:, k, None, None]

    if cam.ortho:
        rdx = rdy = f32(0.0)
        rdz = f32(-1.0)
        ox = x - col(A, 0)
        oy = y - col(A, 1)
        oz = np.broadcast_to(-t0f - col(A, 2), (n, 1, 1))
        bard = np.broadcast_to(-col(ba, 2), (n, 1, 1))
        rdoa = -oz
    else:
        inv = 1.0 / np.sqrt(x * x + y * y + f32(1.0))
        rdx, rdy, rdz = x * inv, y * inv, -inv
        ox = t0f * rdx - col(A, 0)
        oy = t0f * rdy - col(A, 1)
        oz = t0f * rdz - col(A, 2)
        bard = col(ba, 0) * rdx + col(ba, 1) * rdy + col(ba, 2) * rdz
        rdoa = rdx * ox + rdy * oy + rdz * oz
    baba = (ba * ba).sum(axis=1)[:, None, None]
    r2 = (r * r).astype(f32)[:, None, None]
    baoa = col(ba, 0) * ox + col(ba, 1) * oy + col(ba, 2) * oz
    oaoa = ox * ox + oy * oy + oz * oz
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r2 * baba
    h = qb * qb - qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.maximum(h, 0))
        t = (-qb - sq) / qa
        yax = baoa + t * bard
        body = (h >= 0) & (yax > 0) & (yax < baba)
        # end caps: the sphere at the end the infinite-cylinder hit lies beyond
        lowcap = ~(yax > 0)
        cb = np.where(lowcap, rdoa, rdoa - bard)  # rd . (o - a) or rd . (o - b)
        cc = np.where(lowcap, oaoa, oaoa - 2 * baoa + baba) - r2
        h2 = cb * cb - cc
        tcap = -cb - np.sqrt(np.maximum(h2, 0))
    t = np.where(body, t, tcap)
    hit = (body | ((h >= 0) & (h2 > 0))) & (t > -t0f) & rowmask[:, :, None] & colmask[:, None, :]
    k, i, j = np.nonzero(hit)
    pix = rows[k, i] * cam.width + cols[k, j]
    return pix, (t[k, i, j] + t0f[k, 0, 0]), k


def render_frame(cam: Camera, caps: Capsules, colors: np.ndarray, shadows: Shadows | None = None,
                 ground: GroundCache | None = None, outline: bool = True) -> FrameBuffers:
    """Render capsules (``colors`` (C, 3) linear, indexed by ``caps.owner``) over the ground."""
    ground = ground or GroundCache()
    bg, gx, gz, _ = ground.get(cam)
    rgb = bg.copy()
    if shadows is not None:
        _apply_shadows(rgb, cam, gx, gz, shadows)
    H, W = cam.height, cam.width
    depth = np.full(H * W, np.inf, dtype=np.float32)
    owner = np.full(H * W, -1, dtype=np.int64)
    n = len(caps.radius)
    if n:
        a = cam.to_camera(caps.a)
        b = cam.to_camera(caps.b)
        r = np.asarray(caps.radius, dtype=np.float64)
        lo, hi, ok = _screen_boxes(cam, a, b, r)
        idx = np.flatnonzero(ok)
        size = hi[idx] - lo[idx]
        bw = _SIZES[np.searchsorted(_SIZES, size[:, 0])]
        bh = _SIZES[np.searchsorted(_SIZES, size[:, 1])]
        pix_l, t_l, cap_l = [], [], []
        keys = bh * 10000 + bw
        order = np.argsort(keys, kind="stable")
        ks, starts = np.unique(keys[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        for key, s0, s1 in zip(ks, starts, ends, strict=True):
            hh, ww = int(key // 10000), int(key % 10000)
            members = idx[order[s0:s1]]
            step = max(1, _CHUNK // (hh * ww))
            for c0 in range(0, len(members), step):
                m = members[c0:c0 + step]
                pix, t, k = _cast_batch(cam, a[m], b[m], r[m], lo[m], hi[m], hh, ww)
                pix_l.append(pix)
                t_l.append(t)
                cap_l.append(m[k])
        if pix_l:
            pix = np.concatenate(pix_l)
            t = np.concatenate(t_l).astype(np.float32)
            cap = np.concatenate(cap_l)
            np.minimum.at(depth, pix, t)
            win = t <= depth[pix]
            capbuf = np.full(H * W, -1, dtype=np.int64)
            capbuf[pix[win]] = cap[win]
            vis = np.flatnonzero(capbuf >= 0)
            _shade(rgb.reshape(-1, 3), cam, vis, depth[vis], capbuf[vis], a, b, r, caps.owner, colors)
            owner[vis] = caps.owner[capbuf[vis]]
            if outline:
                _outline(rgb, capbuf.reshape(H, W), depth.reshape(H, W))
    return FrameBuffers(rgb=rgb, owner=owner.reshape(H, W), depth=depth.reshape(H, W))


def _shade(flat: np.ndarray, cam: Camera, vis: np.ndarray, t: np.ndarray, cap: np.ndarray, a: np.ndarray,
           b: np.ndarray, r: np.ndarray, owner: np.ndarray, colors: np.ndarray) -> None:
    """Lambert + ambient from the capsule surface normal at each visible pixel."""
    f32 = np.float32
    row, colm = np.divmod(vis, cam.width)
    x = ((colm + 0.5 - cam.width / 2) / cam.scale).astype(f32)
    y = ((cam.height / 2 - (row + 0.5)) / cam.scale).astype(f32)
    if cam.ortho:
        p = np.stack([x, y, -t], axis=-1)
    else:
        rd = np.stack([x, y, -np.ones_like(x)], axis=-1)
        rd /= np.linalg.norm(rd, axis=-1, keepdims=True)
        p = rd * t[:, None]
    A = a[cap].astype(f32)
    ba = (b[cap] - a[cap]).astype(f32)
    pa = p - A
    hcl = np.clip((pa * ba).sum(axis=1) / np.maximum((ba * ba).sum(axis=1), 1e-12), 0, 1)
    nrm = pa - hcl[:, None] * ba
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
    light = (cam.rotation @ LIGHT_DIR).astype(f32)
    lam = np.maximum(nrm @ light, 0)
    # a touch of sky fill from above keeps shadowed sides from going flat
    up = cam.rotation[:, 1].astype(f32)
    fill = 0.12 * (0.5 + 0.5 * (nrm @ up))
    k = AMBIENT + DIFFUSE * lam + fill
    flat[vis] = (colors[owner[cap]].astype(f32) * k[:, None]).astype(f32)


def _outline(rgb: np.ndarray, capbuf: np.ndarray, depth: np.ndarray) -> None:
    """Darken silhouette edges: where the neighbour is background or much farther away."""
    d = np.where(capbuf >= 0, depth, np.inf)
    edge = np.zeros(capbuf.shape, dtype=bool)
    tol = 0.08 + 0.01 * np.where(np.isfinite(d), d, 0)
    for sl_a, sl_b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                       ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        da, db = d[sl_a], d[sl_b]
        # the nearer pixel of a depth jump gets the line
        edge[sl_a] |= (capbuf[sl_a] >= 0) & (db > da + tol[sl_a])
        edge[sl_b] |= (capbuf[sl_b] >= 0) & (da > db + tol[sl_b])
    rgb[edge] *= 0.45
