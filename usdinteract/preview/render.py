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

from dataclasses import dataclass

import numpy as np

from .camera import Camera

LIGHT_DIR = np.array([0.45, 0.8, 0.4]) / np.linalg.norm([0.45, 0.8, 0.4])  # towards the light, world
AMBIENT = 0.32
DIFFUSE = 0.78
SKY = np.array([0.16, 0.18, 0.22])
GROUND = np.array([0.30, 0.30, 0.30])
GRID_MINOR = np.array([0.42, 0.42, 0.42])
GRID_MAJOR = np.array([0.55, 0.55, 0.55])
_SIZES = np.array([4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024, 1536, 2048, 4096])
SHADOW_REACH = 1.6  # a blob's extent, in radii (its falloff matches a Gaussian of that radius)
_CHUNK = 1 << 19  # elements per batch array: keeps temporaries in cache-friendly sizes


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1 / 2.4) - 0.055).astype(np.float32)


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
    """Render result: linear RGB (H, W, 3), owner id per pixel (-1 = none), distance (inf = none).

    ``counts`` (C,) is the number of visible pixels of each owner.
    """

    rgb: np.ndarray
    owner: np.ndarray
    depth: np.ndarray
    counts: np.ndarray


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
    """Background RGB (H, W, 3) float32, ground hit x, z (1e9 off the ground) and metres per pixel (H, W).

    float32 on (H, W) planes built from a row and a column vector: it runs for
    every frame of an orbiting camera and every tile of a sheet.
    """
    f32 = np.float32
    H, W = cam.height, cam.width
    xs = ((np.arange(W) + 0.5 - W / 2) / cam.scale).astype(f32)[None, :]
    ys = ((H / 2 - (np.arange(H) + 0.5)) / cam.scale).astype(f32)[:, None]
    R = cam.rotation.astype(f32)  # rows: right, up, back in world space
    eye = cam.eye.astype(f32)
    if cam.ortho:
        ox, oy, oz = (eye[k] + xs * R[0, k] + ys * R[1, k] for k in range(3))
        dx, dy, dz = (np.full((H, W), -R[2, k], dtype=f32) for k in range(3))
        norm = np.ones((H, W), dtype=f32)
    else:
        ox = oy = oz = None
        dx, dy, dz = (xs * R[0, k] + ys * R[1, k] - R[2, k] for k in range(3))
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
    dyn = dy / norm  # the view ray's world Y component (unit ray)
    on = dyn < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        tp = np.where(on, -(oy if oy is not None else eye[1]) / np.where(on, dy, f32(-1.0)), f32(0.0))
    gx = (ox if ox is not None else eye[0]) + tp * dx
    gz = (oz if oz is not None else eye[2]) + tp * dz
    dist = tp * norm  # distance along the ray to the ground
    # metres covered by one pixel there, to keep grid lines about a pixel wide at any distance
    per_px = (dist / f32(cam.scale)) if not cam.ortho else np.full((H, W), 1.0 / cam.scale, dtype=f32)
    foot = np.where(on, per_px / np.maximum(-dyn, f32(0.15)), f32(1.0))
    inv_foot = f32(1.0) / foot

    def lines(step: float, width_px: float) -> np.ndarray:
        u = gx * f32(1.0 / step) + f32(0.5)
        dxl = np.abs(u - np.floor(u) - f32(0.5))
        u = gz * f32(1.0 / step) + f32(0.5)
        dzl = np.abs(u - np.floor(u) - f32(0.5))
        d = np.minimum(dxl, dzl) * f32(step) * inv_foot
        return np.clip(f32(1.0) - d * f32(1.0 / width_px), f32(0.0), f32(1.0))

    # fade the grid where it is too fine to read, towards the horizon
    fade = np.clip(f32(1.5) - foot * f32(1 / 0.04), f32(0.0), f32(1.0))
    minor = lines(1.0, 0.9) * fade
    major = lines(5.0, 1.4) * fade
    horizon = np.clip(f32(1.0) - np.exp(-dist * f32(1 / 60.0)), f32(0.0), f32(1.0))
    g0, gm, gM, sky = (np.asarray(c, dtype=f32) for c in (GROUND, GRID_MINOR, GRID_MAJOR, SKY))
    col = g0 + minor[..., None] * (gm - g0)
    col += major[..., None] * (gM - col)
    col += horizon[..., None] * (sky - col)
    sky_col = sky * (f32(0.8) + f32(0.4) * np.clip(dyn, f32(0.0), f32(1.0)))[..., None]
    rgb = np.where(on[..., None], col, sky_col)
    far = f32(1e9)  # sky: no ground hit; far away, so no shadow blob reaches it
    return rgb, np.where(on, gx, far), np.where(on, gz, far), foot


def _apply_shadows(rgb: np.ndarray, cam: Camera, gx: np.ndarray, gz: np.ndarray, shadows: Shadows) -> None:
    """Darken the ground under each blob, only within its projected box.

    A blob darkens by ``strength * (1 - d^2 / R^2)^2`` within ``R = SHADOW_REACH
    * radius`` of its centre: the shape of a Gaussian of width ``radius`` near
    the centre, but compact, so the box cut is invisible and the boxes stay
    small. Overlapping blobs multiply. ``gx``/``gz`` are the ground hits
    (``GroundCache`` puts sky pixels far away, so they are never darkened).
    """
    if len(shadows.radius) == 0:
        return
    reach = SHADOW_REACH * np.asarray(shadows.radius, dtype=np.float64)
    cx, cz = shadows.xz[:, 0], shadows.xz[:, 1]
    corners = np.stack([
        np.stack([cx + sx * reach, np.zeros_like(cx), cz + sz * reach], axis=-1)
        for sx in (-1, 1) for sz in (-1, 1)
    ], axis=1)  # (M, 4, 3)
    uv, depth = cam.project(corners)
    H, W = rgb.shape[:2]
    lo = np.clip(np.floor(uv.min(axis=1)).astype(np.int64), 0, [W, H])
    hi = np.clip(np.ceil(uv.max(axis=1)).astype(np.int64) + 1, 0, [W, H])
    ok = (depth > 0).all(axis=1) & (hi[:, 0] > lo[:, 0]) & (hi[:, 1] > lo[:, 1])
    f32 = np.float32
    inv = (1.0 / reach**2).astype(f32).tolist()
    cxs, czs = cx.astype(f32).tolist(), cz.astype(f32).tolist()
    st = np.asarray(shadows.strength, dtype=f32).tolist()
    for m in np.flatnonzero(ok).tolist():
        (x0, y0), (x1, y1) = lo[m].tolist(), hi[m].tolist()
        dx = gx[y0:y1, x0:x1] - f32(cxs[m])
        dz = gz[y0:y1, x0:x1] - f32(czs[m])
        q = np.maximum(f32(1.0) - (dx * dx + dz * dz) * f32(inv[m]), f32(0.0))
        q *= q
        q *= f32(-st[m])
        q += f32(1.0)
        rgb[y0:y1, x0:x1] *= q[..., None]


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
    owner = np.full(H * W, -1, dtype=np.int32)
    n = len(caps.radius)
    counts = np.zeros(len(colors), dtype=np.int64)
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
            capbuf = np.full(H * W, -1, dtype=np.int32)
            capbuf[pix[win]] = cap[win]
            vis = np.flatnonzero(capbuf >= 0)
            _shade(rgb.reshape(-1, 3), cam, vis, depth[vis], capbuf[vis], a, b, r, caps.owner, colors)
            vis_owner = caps.owner[capbuf[vis]]
            owner[vis] = vis_owner
            counts = np.bincount(vis_owner, minlength=len(colors))
            if outline:
                _outline(rgb, vis, depth, W, H)
    return FrameBuffers(rgb=rgb, owner=owner.reshape(H, W), depth=depth.reshape(H, W), counts=counts)


def _shade(flat: np.ndarray, cam: Camera, vis: np.ndarray, t: np.ndarray, cap: np.ndarray, a: np.ndarray,
           b: np.ndarray, r: np.ndarray, owner: np.ndarray, colors: np.ndarray) -> None:
    """Lambert + ambient from the capsule surface normal at each visible pixel (camera space, float32).

    Per-pixel work on separate x, y, z planes (1-D gathers of per-capsule
    values), not (N, 3) rows: several times faster in numpy.
    """
    f32 = np.float32
    row, colm = np.divmod(vis, cam.width)
    x = (colm.astype(f32) + f32(0.5 - cam.width / 2)) * f32(1.0 / cam.scale)
    y = (f32(cam.height / 2 - 0.5) - row.astype(f32)) * f32(1.0 / cam.scale)
    if cam.ortho:
        px, py, pz = x, y, -t
    else:
        s = t / np.sqrt(x * x + y * y + f32(1.0))
        px, py, pz = x * s, y * s, -s
    A = a.astype(f32)
    BA = (b - a).astype(f32)
    inv_baba = (f32(1.0) / np.maximum((BA * BA).sum(axis=1), f32(1e-12))).astype(f32)
    bx, by, bz = BA[:, 0][cap], BA[:, 1][cap], BA[:, 2][cap]
    pax, pay, paz = px - A[:, 0][cap], py - A[:, 1][cap], pz - A[:, 2][cap]
    h = np.clip((pax * bx + pay * by + paz * bz) * inv_baba[cap], f32(0.0), f32(1.0))
    nx, ny, nz = pax - h * bx, pay - h * by, paz - h * bz
    inv_n = f32(1.0) / np.sqrt(np.maximum(nx * nx + ny * ny + nz * nz, f32(1e-18)))
    lx, ly, lz = (cam.rotation @ LIGHT_DIR).astype(f32)
    ux, uy, uz = cam.rotation[:, 1].astype(f32)
    lam = np.maximum((nx * lx + ny * ly + nz * lz) * inv_n, f32(0.0))
    # a touch of sky fill from above keeps shadowed sides from going flat
    fill = f32(0.06) + f32(0.06) * ((nx * ux + ny * uy + nz * uz) * inv_n)
    k = f32(AMBIENT) + f32(DIFFUSE) * lam + fill
    flat[vis] = colors.astype(f32)[owner[cap]] * k[:, None]


def _outline(rgb: np.ndarray, vis: np.ndarray, depth: np.ndarray, width: int, height: int) -> None:
    """Darken silhouette edges: visible pixels whose 4-neighbour is background or much farther away.

    Works on the visible pixels only (``vis``: flat indices, ``depth``: flat,
    inf on background), not the whole frame.
    """
    if not len(vis):
        return
    d = depth[vis]
    tol = np.float32(0.08) + np.float32(0.01) * d
    row, col = np.divmod(vis, width)
    edge = np.zeros(len(vis), dtype=bool)
    for ok, off in ((col > 0, -1), (col < width - 1, 1), (row > 0, -width), (row < height - 1, width)):
        nb = depth[np.where(ok, vis + off, vis)]
        edge |= ok & (nb > d + tol)
    flat = rgb.reshape(-1, 3)
    flat[vis[edge]] *= np.float32(0.45)
