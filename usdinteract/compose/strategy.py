"""How a crowd is run: everyone alike (:class:`CrowdStrategy`) or a hero taking on challengers (:class:`HeroStrategy`).

The composer picks one strategy when it is made and asks it at the few
points where hero mode differs: names and decision priority, where the
opening characters stand, which candidates a character gets and who may be
brought to it, the wait caps and a score bonus, what an idle character does.

Hero mode (the seed's main character): character 0, the hero, stands in the
arena centre and never walks; ``hero.challengers`` others queue on an arc in
front of it and take it on one by one, each brought over (temporal join from
the hero's last patch, or a new pair when the hero had to get up) while the
hero waits; its last ``hero.rest`` opponents sit out, and one it has not met
scores ``hero.new_opponent_weight`` more. The rest of the crowd fights as
usual (and may join the hero's patches spatially).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..ground import wrap_angle
from .movers import Movers
from .settings import ComposerSettings
from .timelines import SoloMotion, Timelines

if TYPE_CHECKING:
    from .candidate_data import CandidateBlock, Instance
    from .candidates import CandidateSearch

HERO = 0                   # the hero is character 0
OPENING_MARGIN = 0.8       # m from the arena edge the opening characters stand at least
FACING = np.radians(40.0)  # a challenger within this of facing the hero counts as facing it
SPOT_MARGIN = 0.5          # m from the arena edge a challenger's waiting spot keeps
# spots tried around the hero, relative to where the challenger is: on the arc in front of it, nearest first;
# or, resting, off to its side
FRONT_STEPS = np.radians([0.0, -20.0, 20.0, -40.0, 40.0])
ASIDE = np.radians([100.0, 130.0, 160.0])


class Recruiting(NamedTuple):
    """Who may be brought to a deciding character: from how far, never whom, busy at most how long after."""

    radius: float
    exclude: tuple[int, ...]
    slack: int


class CrowdStrategy:
    """Everyone alike (the default): the crowd fights, pairs form by proximity and score."""

    hero = False

    def __init__(self, settings: ComposerSettings, characters: int, fps: float, arena: tuple[float, float],
                 timelines: Timelines, movers: Movers) -> None:
        self.settings = settings
        self.arena = arena
        self.timelines = timelines
        self.movers = movers
        self.slack = int(round(settings.mover_slack_seconds * fps))
        self.lookahead_frames = int(round(settings.lookahead_seconds * fps))

    # --- bookkeeping -----------------------------------------------------------------
    def name(self, c: int) -> str:
        """The scene name of character ``c``."""
        return f"char_{c:04d}"

    def priority(self, c: int, priority: int) -> int:
        """Queue priority of ``c``'s decisions (lower decides first among those on one frame)."""
        return priority

    def lookahead(self, c: int) -> int:
        """Frames before its patch ends that ``c`` looks for the next one."""
        return self.lookahead_frames

    # --- the opening ----------------------------------------------------------------
    def waits_on_ring(self, c: int) -> bool:
        """Does ``c`` open the scene alone, waiting for its turn (so not paired)?"""
        return False

    def may_open_pair(self, c: int) -> bool:
        """May ``c`` open the scene paired with ``c + 1``?"""
        return True

    def opening_pose(self, c: int, rng: np.random.Generator) -> np.ndarray:
        """A ground pose (x, z, heading) to try for ``c`` at the start: anywhere, facing anywhere."""
        w, d = self.arena
        p = rng.uniform([OPENING_MARGIN, OPENING_MARGIN], [w - OPENING_MARGIN, d - OPENING_MARGIN])
        return np.array([p[0], p[1], float(rng.uniform(-np.pi, np.pi))])

    # --- candidates -------------------------------------------------------------------
    def candidates(self, search: CandidateSearch, c: int, t: int, free: int,
                   here: np.ndarray) -> list[CandidateBlock]:
        """What ``c`` (free from ``free``, at ``here``) could do next."""
        return search.usual(c, t, free, here)

    def recruiting(self, c: int, partner: int | None, only: int | None) -> Recruiting:
        """Who may be brought to ``c`` (after a patch with ``partner``; ``only``: that one alone)."""
        return Recruiting(self.settings.mover_radius, (c,), self.slack)

    def filter_movers(self, idx: np.ndarray, exclude: tuple[int, ...], ok: np.ndarray) -> np.ndarray:
        """``ok`` (per character of ``idx``) narrowed to those this strategy lets walk over."""
        return ok

    def involves_hero(self, chars: tuple[int, ...]) -> bool:
        """Is the hero among ``chars``?"""
        return False

    def stays_put(self, c: int) -> bool:
        """Does ``c`` never walk to join others?"""
        return False

    def stays_put_array(self, c: np.ndarray) -> np.ndarray:
        """:meth:`stays_put` of each of ``c``."""
        return np.array([self.stays_put(int(x)) for x in c], bool)

    def may_join(self, c: int, inst: Instance) -> bool:
        """May ``c`` join the patch use ``inst`` spatially?"""
        return True

    def wait_caps(self, block: CandidateBlock, caps: np.ndarray) -> np.ndarray:
        """Per candidate, the seconds its launch may wait for the mover (``caps``: the crowd's)."""
        return caps

    def wait_cap(self, chars: list[int]) -> float | None:
        """Seconds a patch of ``chars`` may wait for its mover, if this strategy sets it (else None)."""
        return None

    def score_bonus(self, block: CandidateBlock) -> np.ndarray | float:
        """Added to each candidate's score."""
        return 0.0

    # --- outcomes ---------------------------------------------------------------------
    def idle(self, c: int, t: int) -> SoloMotion | None:
        """What ``c`` does when nothing could be committed for it (None: it looks again later)."""
        return None

    def committed(self, inst: Instance) -> None:
        """``inst`` was committed."""

    def knocked_out(self, c: int, inst: Instance, rng: np.random.Generator) -> bool:
        """``c`` ends ``inst`` knocked down: does it stay down (``eliminate``, a chance)?"""
        return self.settings.eliminate > 0.0 and bool(rng.random() < self.settings.eliminate)

    def left_play(self, c: int) -> None:
        """``c`` was knocked out for good, or walked off."""


class HeroStrategy(CrowdStrategy):
    """Hero mode: character 0 waits in the centre, challengers queue in front of it and take it on in turn."""

    hero = True

    def __init__(self, settings: ComposerSettings, characters: int, fps: float, arena: tuple[float, float],
                 timelines: Timelines, movers: Movers) -> None:
        super().__init__(settings, characters, fps, arena, timelines, movers)
        self.hero_settings = settings.hero
        self.challenger = np.zeros(characters + 1, bool)
        self.challenger[1:min(characters, settings.hero.challengers + 1)] = True
        self.hero_lookahead = int(round(settings.hero.lookahead_seconds * fps))
        self.hero_wait = int(round(settings.hero.wait_seconds * fps))
        self.recent: list[int] = []      # the hero's opponents, in turn
        self.met: set[int] = set()

    def resting(self) -> list[int]:
        """The hero's last opponents, who wait for others to have their turn first."""
        k = min(self.hero_settings.rest, int(self.challenger.sum()) // 2)   # a lone challenger takes the hero on again
        return self.recent[-k:] if k else []

    def name(self, c: int) -> str:
        return "hero" if c == HERO else super().name(c)

    def priority(self, c: int, priority: int) -> int:
        return 0 if c == HERO else priority

    def lookahead(self, c: int) -> int:
        return self.hero_lookahead if c == HERO else self.lookahead_frames

    def waits_on_ring(self, c: int) -> bool:
        # the hero's challengers wait on a ring around it, facing it (the first one opens paired with it)
        return bool(HERO < c and self.challenger[c] and c != 1)

    def may_open_pair(self, c: int) -> bool:
        return not (self.challenger[c + 1] and c != HERO)

    def opening_pose(self, c: int, rng: np.random.Generator) -> np.ndarray:
        w, d = self.arena
        if c == HERO:
            return np.array([w / 2, d / 2, float(rng.uniform(-np.pi, np.pi))])
        if self.waits_on_ring(c):
            a, r = rng.uniform(-np.pi, np.pi), rng.uniform(self.hero_settings.ring[0], self.hero_settings.ring[1])
            x, z = w / 2 + r * np.sin(a), d / 2 + r * np.cos(a)
            return np.array([x, z, float(np.arctan2(w / 2 - x, d / 2 - z))])
        return super().opening_pose(c, rng)

    def candidates(self, search: CandidateSearch, c: int, t: int, free: int,
                   here: np.ndarray) -> list[CandidateBlock]:
        if self.challenger[c]:
            return self.challenge(search, c, t, free, here)
        return super().candidates(search, c, t, free, here)

    def challenge(self, search: CandidateSearch, c: int, t: int, free: int,
                  here: np.ndarray) -> list[CandidateBlock]:
        """Challenger ``c`` only takes the hero on (who waits for it), next or joining in."""
        tl = self.timelines
        out: list[CandidateBlock] = []
        if not tl.movable[c] or c in self.resting():
            return out
        last, hero_free = tl.last[HERO], int(tl.busy_until[HERO])
        if hero_free <= free + self.hero_wait:
            if last is not None and last.end == hero_free and not last.extended and c not in last.characters:
                out += search.temporal(HERO, t, last, only=c)
            elif last is None and tl.walkable[HERO]:
                out += search.new_pair(HERO, t, tl.pose_at(HERO, max(t, hero_free)), only=c)
        out += [k for k in search.spatial(c, t, free, here) if HERO in k.source[0].characters]
        return out

    def recruiting(self, c: int, partner: int | None, only: int | None) -> Recruiting:
        slack = self.hero_wait if (c == HERO or only is not None) else self.slack
        if c != HERO:
            return Recruiting(self.settings.mover_radius, (c,), slack)
        partners = (partner,) if partner is not None else ()
        # nobody brings the hero over; its own opponents come from its challengers
        return Recruiting(self.hero_settings.radius, (c, *partners, *self.resting()), slack)

    def filter_movers(self, idx: np.ndarray, exclude: tuple[int, ...], ok: np.ndarray) -> np.ndarray:
        return ok & (self.challenger[idx] if HERO in exclude else idx != HERO)

    def involves_hero(self, chars: tuple[int, ...]) -> bool:
        return HERO in chars

    def stays_put(self, c: int) -> bool:
        return c == HERO

    def may_join(self, c: int, inst: Instance) -> bool:
        return not (HERO in inst.characters and c in self.resting())

    def wait_caps(self, block: CandidateBlock, caps: np.ndarray) -> np.ndarray:
        return np.where((block.role1 == HERO) | (block.role2 == HERO), self.hero_settings.max_wait, caps)

    def wait_cap(self, chars: list[int]) -> float | None:
        return self.hero_settings.max_wait if HERO in chars else None

    def score_bonus(self, block: CandidateBlock) -> np.ndarray | float:
        # an opponent the hero has not met scores more
        opponent = np.where(block.role1 == HERO, block.role2, np.where(block.role2 == HERO, block.role1, -1))
        new = np.array([o >= 0 and o not in self.met for o in opponent], bool)
        return self.hero_settings.new_opponent_weight * new

    def idle(self, c: int, t: int) -> SoloMotion | None:
        return self.approach(c, t) if self.challenger[c] else None

    def committed(self, inst: Instance) -> None:
        if HERO in inst.characters:
            opponent = inst.characters[0] + inst.characters[1]
            self.recent.append(opponent)
            self.met.add(opponent)

    def knocked_out(self, c: int, inst: Instance, rng: np.random.Generator) -> bool:
        if c == HERO:
            return False
        if HERO in inst.characters:
            return self.settings.eliminate > 0.0      # with elimination on, the hero's defeated challengers leave
        return super().knocked_out(c, inst, rng)

    def left_play(self, c: int) -> None:
        """A defeated (or departed) challenger leaves the queue; the crowd character nearest the hero takes its
        place."""
        if not self.challenger[c]:
            return
        self.challenger[c] = False
        tl = self.timelines
        n = tl.count
        pool = np.nonzero(~self.challenger[:n] & tl.in_play(np.arange(n)) & tl.movable)[0]
        pool = pool[pool != HERO]
        if pool.size:
            hero = tl.pose_at(HERO, int(tl.busy_until[HERO]))
            where = tl.root[pool, np.minimum(tl.busy_until[pool], tl.length - 1)]
            self.challenger[pool[int(np.argmin(np.hypot(where[:, 0] - hero[0], where[:, 1] - hero[1])))]] = True

    def approach(self, c: int, t: int) -> SoloMotion | None:
        """A free challenger takes its place around the hero (None: it is there already, or cannot get there).

        The next patch's newcomer slot is in front of the hero (about where its
        last opponent stood), so challengers wait on an arc in front of it,
        facing it; the ones that just had their turn step out of that arc.
        """
        tl = self.timelines
        if not tl.walkable[c] or tl.enter[HERO] < 0:
            return None
        p = tl.pose_at(c, t)
        h = tl.pose_at(HERO, max(t, int(tl.busy_until[HERO])))
        dx, dz = p[0] - h[0], p[1] - h[1]
        r = float(np.hypot(dx, dz))
        rel = float(wrap_angle(np.arctan2(dx, dz) - h[2]))
        facing = abs(float(wrap_angle(np.arctan2(-dx, -dz) - p[2]))) <= FACING
        lo, hi = self.hero_settings.ring
        front = self.hero_settings.front
        if c in self.resting():
            there = r >= lo and abs(rel) >= front
            angles = np.sign(rel or 1.0) * ASIDE
        else:
            there = lo <= r <= hi and abs(rel) <= front and facing
            angles = np.clip(rel, -front, front) + FRONT_STEPS
            angles = np.unique(np.clip(angles, -front, front))
            angles = angles[np.argsort(np.abs(angles - rel), kind="stable")]     # nearest spots first
        if there:
            return None
        w, d = self.arena
        rr = float(np.clip(r, lo, 0.5 * (lo + hi)))
        targets = []
        for a in angles:
            x = float(np.clip(h[0] + rr * np.sin(h[2] + a), SPOT_MARGIN, w - SPOT_MARGIN))
            z = float(np.clip(h[1] + rr * np.cos(h[2] + a), SPOT_MARGIN, d - SPOT_MARGIN))
            targets.append(np.array([x, z, float(np.arctan2(h[0] - x, h[1] - z))]))
        return self.movers.walk_to_first(c, t, targets)
