"""The scene writer's cheaper extents give the code before's values bit for bit: the prepared body bounds box by box,
the placed union of a character's frames from the frames that can hold an extreme, every character's union in one
pass over its distinct frames (``segment_unions``). The reference functions are the code before, verbatim."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from usdinteract.compose.body import SkinnedBounds, body_mesh, segment_unions, union_bounds
from usdinteract.motion.clip import yaw_rotation
from usdinteract.motion.fk import world_components


def _rotation_columns_before(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, xw, yw, zw = x * y, x * z, y * z, x * w, y * w, z * w
    out = np.empty((q.shape[1], 9, q.shape[2]))
    for k, (a, b, op) in enumerate(((yy, zz, 1), (xy, zw, 2), (xz, yw, -2), (xy, zw, -2), (xx, zz, 1), (yz, xw, 2),
                                    (xz, yw, 2), (yz, xw, -2), (xx, yy, 1))):
        o = out[:, k]
        (np.subtract if op == -2 else np.add)(a, b, out=o)
        np.multiply(2, o, out=o)
        if op == 1:
            np.subtract(1, o, out=o)
    return out.reshape(q.shape[1], 3, 3 * q.shape[2])


def _quat_matrices_before(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(q.shape[:-1] + (3, 3))


def _bounds_before(self: SkinnedBounds, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """SkinnedBounds.__call__ before: every box and frame in one product."""
    wq, wp = world_components(self.skeleton, rotations, translations)   # (4, J, F), (3, J, F)
    nf = wq.shape[2]
    lo = np.full((nf, 3), np.inf)
    hi = np.full((nf, 3), -np.inf)
    bj = self.box_joints
    if len(bj):
        moved = (self.box_local @ _rotation_columns_before(wq[:, bj])).reshape(len(bj), 4, 3, nf)  # (B, 4, 3, F)
        mid = moved[:, 0] + wp[:, bj].transpose(1, 0, 2)
        reach = np.abs(moved[:, 1])
        reach += np.abs(moved[:, 2])
        reach += np.abs(moved[:, 3])
        lo = np.minimum(lo, (mid - reach).min(axis=0).T)
        hi = np.maximum(hi, (mid + reach).max(axis=0).T)
    if len(self.loose_joints):
        mats = _quat_matrices_before(wq[:, self.loose_joints].transpose(2, 1, 0))  # (F, J', 3, 3)
        for m, (j, offsets) in enumerate(zip(self.loose_joints, self.loose_offsets, strict=True)):
            moved_pts = mats[:, m] @ offsets.T  # (F, 3, n)
            lo = np.minimum(lo, moved_pts.min(axis=2) + wp[:, j].T)
            hi = np.maximum(hi, moved_pts.max(axis=2) + wp[:, j].T)
    return np.stack([lo, hi], axis=1)


def _union_before(bounds, yaw=None, translation=None) -> np.ndarray:
    """union_bounds before: every frame's eight corners placed."""
    bounds = np.asarray(bounds, dtype=np.float64)
    if yaw is None:
        return np.stack([bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)])
    pick = np.array([[i >> k & 1 for k in range(3)] for i in range(8)])  # corner i takes max on axis k if bit k
    corners = np.where(pick[None], bounds[:, 1][:, None], bounds[:, 0][:, None])  # (F, 8, 3)
    placed = yaw_rotation(np.asarray(yaw, dtype=np.float64)).as_matrix()[:, None] @ corners[..., None]
    placed = placed[..., 0] + np.asarray(translation, dtype=np.float64)[:, None]
    return np.stack([placed.min(axis=(0, 1)), placed.max(axis=(0, 1))])


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.fixture(scope="module")
def skeletons(builtin_lib):
    """The built-in fighter, and the same skeleton bound in a turned rest pose (bind rotations not identity)."""
    sk = builtin_lib.unit_motion(builtin_lib.units[0]).skeleton
    turned = Rotation.random(sk.num_joints, random_state=np.random.default_rng(3)).as_quat()
    return [sk, dataclasses.replace(sk, rest_rotations=turned, roles=dict(sk.roles))]


def _poses(skeleton, frames: int, rng: np.random.Generator, scale: float = 1.0):
    rot = Rotation.random(frames * skeleton.num_joints, random_state=rng).as_quat().reshape(frames, skeleton.num_joints, 4)
    rot *= rng.uniform(0.5, 2.0, (frames, skeleton.num_joints, 1))   # unnormalized: FK normalizes
    tr = np.broadcast_to(skeleton.rest_translations, (frames, skeleton.num_joints, 3)).copy()
    tr[:, 0] += rng.uniform(-scale, scale, (frames, 3))
    return rot, tr


@pytest.mark.parametrize("frames", [0, 1, 2, 5, 300, 4097])
def test_box_by_box_bounds_are_the_bounds_before(skeletons, builtin_lib, frames):
    rng = np.random.default_rng(frames)
    for sk in skeletons:
        pts, _, _, joints = body_mesh(sk)
        bounds = SkinnedBounds(sk, pts, joints)
        for scale in (3.0, 300.0):
            rot, tr = _poses(sk, frames, rng, scale)
            assert _same(bounds(rot, tr), _bounds_before(bounds, rot, tr))
            assert _same(bounds(rot.astype(np.float32), tr.astype(np.float32)),
                         _bounds_before(bounds, rot.astype(np.float32), tr.astype(np.float32)))
    clip = builtin_lib.unit_motion(builtin_lib.units[1])   # real motion, frames sliced (strided rows)
    sk = clip.skeleton
    bounds = SkinnedBounds(sk, *body_mesh(sk)[::3])
    assert _same(bounds(clip.rotations[::2], clip.translations[::2]),
                 _bounds_before(bounds, clip.rotations[::2], clip.translations[::2]))


def test_boxes_on_some_joints_and_loose_vertices_are_the_bounds_before(skeletons):
    """Boxes on a few joints only (their rotation columns taken out of the world rotations), repeated joints out
    of order, and vertices in no box."""
    rng = np.random.default_rng(7)
    for sk in skeletons:
        pts, _, _, joints = body_mesh(sk)
        g = np.arange(len(pts)).reshape(-1, 8)
        pick = g[[5, 0, 5, 3, 9]].reshape(-1)   # five boxes on three or four joints, one box twice
        stray = rng.uniform(-0.5, 0.5, (5, 3))
        some = np.concatenate([pts[pick], stray])
        some_joints = np.concatenate([joints[pick], rng.integers(0, sk.num_joints, 5)]).astype(np.int32)
        for p, j in ((pts[pick], joints[pick]), (some, some_joints)):
            bounds = SkinnedBounds(sk, p, j)
            rot, tr = _poses(sk, 64, rng)
            assert _same(bounds(rot, tr), _bounds_before(bounds, rot, tr))


def _boxes(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    centre = rng.normal(0.0, spread, (n, 3))
    half = rng.uniform(0.0, 1.0, (n, 3))
    return np.stack([centre - half, centre + half], axis=1)


@pytest.mark.parametrize("seed", range(6))
def test_placed_union_is_the_union_before(seed):
    rng = np.random.default_rng(seed)
    for n in (1, 2, 3, 17, 500):
        for spread, far in ((1.0, 5.0), (1e-3, 1e6), (50.0, 0.0)):
            boxes = _boxes(rng, n, spread)
            yaw = rng.uniform(-40.0, 40.0, n)
            yaw[rng.random(n) < 0.2] = 0.0
            yaw[rng.random(n) < 0.2] = rng.uniform(-1e-4, 1e-4)   # below the rotation vector's series cut
            off = rng.normal(0.0, far, (n, 3))
            assert _same(union_bounds(boxes, yaw, off), _union_before(boxes, yaw, off))
            # one yaw and offset for every frame, and held frames (ties: many frames at the extreme)
            held = boxes[rng.integers(0, n, 4 * n)]
            assert _same(union_bounds(held, yaw[:1], off[:1]), _union_before(held, yaw[:1], off[:1]))
            assert _same(union_bounds(boxes), _union_before(boxes))


def test_placed_union_of_flat_and_odd_boxes_is_the_union_before():
    """Boxes of no size, boxes at the origin, quarter turns (exact zeros in the matrices), not finite values."""
    rng = np.random.default_rng(11)
    pts = rng.normal(0.0, 1.0, (40, 1, 3))
    flat = np.concatenate([pts, pts], axis=1)
    yaw = rng.integers(-8, 9, 40) * (np.pi / 2)
    off = rng.normal(0.0, 3.0, (40, 3))
    for boxes in (flat, np.zeros((40, 2, 3)), np.round(_boxes(rng, 40, 2.0), 1)):
        for t in (off, np.zeros((40, 3))):
            got, want = union_bounds(boxes, yaw, t), _union_before(boxes, yaw, t)
            assert np.array_equal(got, want)   # an extreme of exactly 0 may be -0 or +0 (min of a tie of zeros)
            assert _same(got + np.array([[-0.01], [0.01]]), want + np.array([[-0.01], [0.01]]))
    boxes = _boxes(rng, 40, 2.0)
    for bad in (np.nan, np.inf, -np.inf):
        odd = boxes.copy()
        odd[7, 0, 1] = bad
        assert np.array_equal(union_bounds(odd, yaw, off), _union_before(odd, yaw, off), equal_nan=True)
    empty = np.stack([np.full((3, 3), np.inf), np.full((3, 3), -np.inf)], axis=1)   # a body with no boxes
    assert np.array_equal(union_bounds(empty, yaw[:3], off[:3]), _union_before(empty, yaw[:3], off[:3]),
                          equal_nan=True)
    with pytest.raises(ValueError):
        union_bounds(np.zeros((0, 2, 3)), np.zeros(0), np.zeros((0, 3)))


def _frame_map(rng: np.random.Generator, frames: int, timeline: int):
    """A character's (timeline frame, piece) at each scene frame, as the planner's pieces give them: each piece
    plays some frames, then holds its last one; the first piece's first frame held before it starts."""
    cuts = np.sort(rng.choice(np.arange(1, frames), size=rng.integers(0, min(12, frames - 1) + 1),
                              replace=False))
    starts = np.concatenate([[rng.integers(0, 20)], cuts])
    starts = np.unique(np.minimum(starts, frames - 1))
    until = np.concatenate([starts[1:] - 1, [frames - 1]])
    idx, which = np.empty(frames, dtype=np.int64), np.empty(frames, dtype=np.int64)
    idx[:starts[0]], which[:starts[0]] = -1, 0
    for i, (s, u) in enumerate(zip(starts.tolist(), until.tolist(), strict=True)):
        count = int(rng.integers(1, 2 * (u - s + 1) + 1))
        first = int(rng.integers(0, timeline - count + 1)) if count <= timeline else 0
        t = np.arange(s, u + 1)
        idx[s:u + 1] = first + np.minimum(t - s, min(count, timeline) - 1)
        which[s:u + 1] = i
    idx[:starts[0]] = idx[starts[0]]
    return idx, which, len(starts)


@pytest.mark.parametrize("seed", range(4))
def test_every_characters_union_at_once_is_each_ones_union_before(seed):
    """What the scene writer does for a tile's characters: each one's distinct (frame, piece) pairs, one segment
    each, the pieces' rotation matrices made in one call, against each character's union before (every shown
    frame, one yaw per frame)."""
    rng = np.random.default_rng(seed)
    timeline = _boxes(rng, 3000, 2.0)
    chars = []
    for _ in range(30):
        idx, which, n = _frame_map(rng, int(rng.integers(1, 400)), len(timeline))
        chars.append((idx, which, rng.uniform(-9.0, 9.0, n), rng.normal(0.0, 20.0, (n, 3))))
    for reuse in (True, False):
        want = [_union_before(timeline[idx]) if reuse else _union_before(timeline[idx], yaw[which], off[which])
                for idx, which, yaw, off in chars]
        frames, piece, first = [], [], 0
        for idx, which, yaw, _ in chars:
            new = np.ones(len(idx), dtype=bool)
            new[1:] = (idx[1:] != idx[:-1]) | (which[1:] != which[:-1])
            frames.append(timeline[idx[new]])
            piece.append(which[new] + first)
            first += len(yaw)
        starts = np.concatenate([[0], np.cumsum([len(f) for f in frames[:-1]])])
        if reuse:
            got = segment_unions(np.concatenate(frames), starts)
        else:
            p = np.concatenate(piece)
            turns = yaw_rotation(np.concatenate([c[2] for c in chars])).as_matrix()
            got = segment_unions(np.concatenate(frames), starts, turns[p], np.concatenate([c[3] for c in chars])[p])
        assert got.shape == (len(chars), 2, 3)
        assert all(_same(g, w) for g, w in zip(got, want, strict=True))


def test_segments_must_each_hold_a_frame():
    boxes = np.zeros((4, 2, 3))
    for starts in ([], [1], [0, 2, 2], [0, 4]):
        with pytest.raises(ValueError):
            segment_unions(boxes, starts)
