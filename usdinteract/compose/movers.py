"""Characters moving on their own: brought to a patch, getting up, walking in, taking a spot.

A character brought to a patch (a *mover*) walks with the seed's locomotion
planner: first into the nearest standard pose it can walk in (getting up
when it is down), then unit by unit to its slot, keeping clear of where the
characters near its way will be. A character no patch takes in a pose it
cannot walk from gets back up on its own; newcomers walk in from outside an
arena edge. Every motion here is checked against the committed timelines
before it is handed back to be committed.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from ..ground import wrap_angle
from .locomotion import Locomotion, plan_path, there
from .prepared import PreparedPatches
from .spatial import torso_discs
from .timelines import NewTimeline, SoloMotion, Timelines

CORRIDOR = 1.0        # m around a walk's start and end in which others count as obstacles
PATH_CACHE = 20_000   # planned walks remembered (by start, target, mover's pose and obstacles)
ENTRY_TRIES = 4       # arena edges tried for a newcomer per decision
ENTRY_EDGE = 0.4      # m outside (walking in) or inside (cannot walk) the edge a newcomer appears at
EXIT_BEYOND = 0.8     # m outside the arena edge a departing character walks to
EXIT_STRETCH = 8.0    # m walked at most in one go on the way out
# heading pointing into the arena from each side (z = 0, z = depth, x = 0, x = width)
INWARD = (0.0, np.pi, np.pi / 2, -np.pi / 2)


class _TooLong(NamedTuple):
    """A cached walk the planner found none of within ``budget`` frames."""

    budget: float


_UNPLANNED = object()


class WalkPlan(NamedTuple):
    """Units a mover plays (getting up first, then walking), their junction yaws, and the frames they take."""

    units: list[str]
    yaws: list[float]
    frames: int


class Movers:
    """Plans and checks the solo motions of characters against the committed ``timelines``."""

    def __init__(self, locomotion: Locomotion, timelines: Timelines, prepared: PreparedPatches,
                 stats: dict) -> None:
        self.locomotion = locomotion
        self.timelines = timelines
        self.prepared = prepared
        self.stats = stats
        self.fps = locomotion.fps
        self._paths: dict[tuple, list[int] | _TooLong | None] = {}

    def stride(self, c: int) -> float:
        """``c``'s strides over the library's (its legs' length over the library skeleton's; 1 for its body)."""
        body = self.timelines.body
        return 1.0 if body is None else float(body.legs[c])

    def plan(self, mover: int, start: np.ndarray, target: np.ndarray, sets_off: int,
             arrives: int, max_frames: float = np.inf) -> WalkPlan | None:
        """The seed's locomotion planner for ``mover`` brought from ``start`` to ``target``.

        To the nearest standard pose it can walk in (getting up first when it
        is down), then unit by unit to the target, keeping clear of where the
        characters near its way are between ``sets_off`` and ``arrives``
        (frames, about). No units when it is already there; None when no walk
        gets there (or none in ``max_frames``, getting up included: the planner
        gives up once every path it still follows must take longer).
        """
        tl, loco = self.timelines, self.locomotion
        stride = self.stride(mover)
        getting_up = [] if tl.walkable[mover] else (loco.recovery_units(tl.pose[mover]) or [])
        if getting_up:
            start = loco.chain_points(getting_up, start, stride=stride)[0][-1]
        moves = loco.moves_for(tl.ready_pose[mover], stride)
        if moves is None:
            return None
        up = sum(loco.tracks[u].frames - 1 for u in getting_up)
        budget = max_frames - up
        # a walk no chain of units makes in time is ruled out before its obstacles are looked up
        if np.isfinite(budget) and not there(start, target) and not moves.arrives_within(start, target, budget):
            return None
        near = tl.nearby(np.minimum(start[:2], target[:2]) - CORRIDOR, np.maximum(start[:2], target[:2]) + CORRIDOR)
        near = near[near != mover]
        obstacles = None
        if near.size:
            times = np.minimum(np.array([sets_off, (sets_off + arrives) // 2, arrives]), tl.length - 1)
            obstacles = tl.disc[near[:, None], times[None, :], :2].reshape(-1, 2)
            obstacles = obstacles[~np.isnan(obstacles[:, 0])]
        # the same walk among the same obstacles is asked for again and again (candidates sharing a slot, retries)
        key = (tl.ready_pose[mover], stride, np.asarray(start, float).tobytes(), np.asarray(target, float).tobytes(),
               None if obstacles is None else obstacles.tobytes())
        steps = self._paths.get(key, _UNPLANNED)
        if isinstance(steps, _TooLong):
            # given up on within a budget: the same again for no more, planned anew for more
            steps = None if budget <= steps.budget else _UNPLANNED
        if steps is _UNPLANNED:
            if len(self._paths) >= PATH_CACHE:
                self._paths.clear()
            steps = plan_path(start, target, moves, obstacles=obstacles, max_frames=budget)
            # None within a budget may be the budget's doing: it holds for that budget or less
            self._paths[key] = _TooLong(budget) if steps is None and np.isfinite(budget) else steps
        if steps is None:
            return None
        units = getting_up + [moves.names[i] for i in steps]
        frames = up + sum(loco.tracks[moves.names[i]].frames - 1 for i in steps)
        return WalkPlan(units, [0.0] * len(getting_up) + [float(moves.yaw[i]) for i in steps], frames)

    def plan_arrival(self, mover: int, free: int, target: np.ndarray, earliest: int,
                     latest: float = np.inf) -> WalkPlan | None:
        """Plan ``mover``'s walk from where it is free (frame ``free``) to ``target``, for a patch from ``earliest``
        (None as well when it cannot arrive by frame ``latest``, or at all)."""
        start = self.timelines.pose_at(mover, free)
        walk_frames = int(self.locomotion.travel_time(start, target, self.stride(mover)) * self.fps)
        eta = free + walk_frames + int(self.timelines.ready_frames[mover])
        return self.plan(mover, start, target, free, max(earliest, eta), latest - free)

    def get_up(self, c: int, t: int) -> SoloMotion | None:
        """``c``, in a pose it cannot walk from (knocked down), gets back up from frame ``t`` unless someone is in the way."""
        units = self.locomotion.recovery_units(self.timelines.pose[c])
        if not units:
            return None
        root, torso, placed = self.locomotion.chain_points(units, self.timelines.pose_at(c, t), stride=self.stride(c))
        end = t + root.shape[0] - 1
        if end >= self.timelines.length:
            return None
        disc = torso_discs(torso)
        if self.timelines.collides({c: NewTimeline(t, torso, disc)}, end, disc[:, :2]):
            self.stats["rejected_collision"] += 1
            return None
        self.stats["recoveries"] += 1
        return SoloMotion(root, torso, disc, placed, self.locomotion.tracks[units[-1]].end_pose)

    def walk_to_first(self, c: int, t: int, targets: Iterable[np.ndarray]) -> SoloMotion | None:
        """``c`` walks from frame ``t`` to the first of ``targets`` it can reach without touching anyone."""
        start = self.timelines.pose_at(c, t)
        for target in targets:
            eta = t + int(self.locomotion.travel_time(start, target, self.stride(c)) * self.fps)
            plan = self.plan(c, start, target, t, eta)
            if plan is None or not plan.units:
                continue
            root, torso, placed = self.locomotion.chain_points(plan.units, start, plan.yaws, self.stride(c))
            end = t + root.shape[0] - 1
            if end >= self.timelines.length:
                return None
            disc = torso_discs(torso)
            if self.timelines.collides({c: NewTimeline(t, torso, disc, root)}, end, root[:, :2]):
                self.stats["rejected_collision"] += 1
                continue
            return SoloMotion(root, torso, disc, placed, self.timelines.pose[c])
        return None

    def walk_out(self, c: int, t: int, arena: tuple[float, float]) -> SoloMotion | None:
        """``c`` walks off the arena from frame ``t`` over one of its two nearest edges, without touching anyone.

        An edge further than ``EXIT_STRETCH`` is walked towards in stretches
        (the motion ends inside the arena; walk on from there). None when
        every way is blocked.
        """
        x, z, _h = self.timelines.pose_at(c, t)
        width, depth = arena
        # distance to each edge, and the point just beyond it straight out (heading facing out)
        ways = sorted([(z, x, -EXIT_BEYOND, np.pi), (depth - z, x, depth + EXIT_BEYOND, 0.0),
                       (x, -EXIT_BEYOND, z, -np.pi / 2), (width - x, width + EXIT_BEYOND, z, np.pi / 2)])
        targets = []
        for dist, tx, tz, heading in ways[:2]:
            if dist + EXIT_BEYOND > EXIT_STRETCH:
                k = EXIT_STRETCH / (dist + EXIT_BEYOND)
                tx, tz = x + k * (tx - x), z + k * (tz - z)
            targets.append(np.array([tx, tz, heading]))
        return self.walk_to_first(c, t, targets)

    def walk_in(self, c: int, t: int, pose: str, rng: np.random.Generator,
                arena: tuple[float, float]) -> SoloMotion | None:
        """Newcomer ``c`` (in ``pose``) walks in from outside a random arena edge at ``t``; None when blocked.

        One that cannot walk appears just inside the edge instead.
        """
        width, depth = arena
        loco = self.locomotion
        moves = loco.moves.get(pose)
        walk = None
        if moves is not None:
            for k, name in enumerate(moves.names):
                if loco.tracks[name].label == "walk" and moves.yaw[k] == 0.0 and walk is None:
                    walk = k
        for _attempt in range(ENTRY_TRIES):
            side = int(rng.integers(4))
            along = float(rng.uniform(1.0, (width if side < 2 else depth) - 1.0))
            inward = INWARD[side]
            edge = -ENTRY_EDGE if walk is not None else ENTRY_EDGE
            x, z = [(along, edge), (along, depth - edge), (edge, along), (width - edge, along)][side]
            if walk is None:
                start3 = np.array([x, z, inward])
                root = start3[None]
                torso = self.prepared.standing_torso(start3, pose)[None]
                placed = []
            else:
                # walk units drift off their heading (a bladed guard), so aim the walk's displacement inward
                drift = float(np.arctan2(moves.dx[walk], moves.dz[walk]))
                start3 = np.array([x, z, float(wrap_angle(inward - drift))])
                root, torso, placed = loco.chain_points([moves.names[walk]] * 2, start3, stride=self.stride(c))
            inside = (root[:, 0] >= 0) & (root[:, 0] <= width) & (root[:, 1] >= 0) & (root[:, 1] <= depth)
            if not inside[-1]:
                continue
            end = min(self.timelines.length - 1, t + root.shape[0] - 1)
            n = end - t + 1
            disc = torso_discs(torso[:n])
            if self.timelines.collides({c: NewTimeline(t, torso[:n], disc)}, end, disc[:, :2]):
                continue
            return SoloMotion(root[:n], torso[:n], disc, placed, pose)
        return None
