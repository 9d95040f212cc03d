"""The composer's tunables: one frozen :class:`ComposerSettings` (hero mode's in a nested :class:`HeroSettings`).

Lengths are metres, times seconds unless a name says frames. The defaults
are the values the composer has been tuned with; ``Composer(settings=...)``
takes another set (``dataclasses.replace(DEFAULT_SETTINGS, max_wait=6.0)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class HeroSettings:
    """Hero mode: character 0 stands in the arena centre and takes on queued challengers one by one."""

    challengers: int = 8              # characters that queue around the hero and take it on one by one
    ring: tuple[float, float] = (1.6, 2.6)  # m from the hero its challengers wait at
    front_degrees: float = 35.0       # half-angle of the arc in front of the hero its challengers wait on
    rest: int = 3                     # the hero's last opponents sit this many turns out
    new_opponent_weight: float = 8000.0  # score for an opponent the hero has not met yet
    radius: float = 14.0              # m: the hero's opponents come from this far
    lookahead_seconds: float = 3.0    # the hero picks its next opponent this long before it is free
    wait_seconds: float = 3.0         # challengers commit to the hero this long before it is free
    max_wait: float = 4.0             # s the hero waits at most for an opponent to arrive

    @property
    def front(self) -> float:
        """``front_degrees`` in radians."""
        return float(np.radians(self.front_degrees))


@dataclass(frozen=True)
class ComposerSettings:
    """Every tunable of the composer (Eq. 1's weights and the preferences are the scorer's, not here)."""

    density_radius: float = 3.0       # m around a patch's centre counted as its density
    arena_area: float = 4.0           # m² per character of the default arena (arena=None)
    pad_seconds: float = 12.0         # commitments may run past the end of the scene by this much
    entry_spread: float = 0.35        # newcomers enter over this fraction of the scene
    grid_cell: float = 3.0            # m: cell of the spatial hash of the characters' futures

    # candidates per decision
    max_rows: int = 24                # table rows per decision considered in full (pre-ranked by Eq. 1)
    max_movers: int = 3               # nearest free characters tried per partner slot
    new_patches: int = 12             # patches tried (nearest configurations, Eq. 3) for a new pair
    max_checks: int = 10              # candidates fully planned and collision-tested per decision
    retry_checks: int = 2             # ... per decision of a character whose last one found nothing
    mover_radius: float = 6.0         # m: free characters this close can be brought to a patch
    meet_distance: float = 0.0        # m: two further apart than this may both walk to meet halfway

    # timing (not in the seed's Eq. 1, which ignores time)
    wait_weight: float = 1000.0       # score lost per second a candidate waits for its movers
    max_wait: float = 3.0             # s a character waits at most for its partner to walk over (then it stays free)
    lookahead_seconds: float = 2.5    # a character looks for its next patch this long before its current one ends
    mover_slack_seconds: float = 0.5  # a character still busy this long after a patch could launch may be brought
    retry_frames: int = 8             # a character with nothing to do looks again after this (times its failures)
    max_retry_frames: int = 24        # ... but at least this often

    # partner switching
    opponent_weight: float = 3000.0   # score (times ``switching``) of a partner a character has not fought yet
    repeat_weight: float = 3000.0     # score lost (times ``switching``) per patch beyond repeat_free a pair fights in a row
    repeat_free: int = 3              # patches a pair fights in a row before carrying on loses score
    join_weight: float = 10000.0      # score (times ``switching``) of a patch a free character nearby can join
    join_delay: float = 8.0           # s: ... when it would not wait longer than this to launch (walks included)
    group_weight: float = 30000.0     # score (times ``switching``) of a patch of three or four characters (a new group)
    group_openings: float = 0.2       # share of the opening groups that stand in a 3-4 character patch's start

    # the crowd's controls (the CLI's and api.compose's knobs; Composer's keywords of the same names override them)
    arrivals: float = 0.2             # share of the characters that walk in from an arena edge after the start
    departures: float = 0.0           # share that, once a fight is over, walk off the arena and leave the scene
    switching: float = 0.5            # 0..1: how much a character prefers a new partner to carrying on
    eliminate: float = 0.0            # 0..1: chance a knocked-down character stays down and leaves play
    remove_after: float | None = None  # s an eliminated character lies before it is removed (None: it stays)

    departure_window: tuple[float, float] = (0.25, 0.75)   # of the scene: when the departing ones may go
    departure_grace: float = 10.0     # s after its time one that never found a fight leaves anyway

    hero: HeroSettings = field(default_factory=HeroSettings)


DEFAULT_SETTINGS = ComposerSettings()

SHARES = ("arrivals", "departures", "switching", "eliminate")   # controls that are shares (0..1)


def with_controls(settings: ComposerSettings, **controls: float | None) -> ComposerSettings:
    """``settings`` with the crowd controls that are given (not None) in place; ``density`` (characters per m²)
    sets ``arena_area``. Raises ValueError naming the control when one is out of range."""
    given = {k: v for k, v in controls.items() if v is not None}
    for k, v in given.items():
        if k in SHARES and not 0.0 <= float(v) <= 1.0:
            raise ValueError(f"{k} must be a share between 0 and 1, got {v:g}")
        if k == "density" and not float(v) > 0.0:
            raise ValueError(f"density must be positive (characters per m²), got {v:g}")
        if k == "remove_after" and not float(v) >= 0.0:
            raise ValueError(f"remove_after must be zero or more seconds, got {v:g}")
    if "density" in given:
        given["arena_area"] = 1.0 / float(given.pop("density"))
    unknown = set(given) - set(SHARES) - {"remove_after", "arena_area"}
    if unknown:
        raise ValueError(f"unknown control(s) {', '.join(sorted(unknown))}")
    return replace(settings, **{k: float(v) for k, v in given.items()}) if given else settings


def default_arena(characters: int, area_per_character: float = DEFAULT_SETTINGS.arena_area) -> tuple[float, float]:
    """The arena ``arena=None`` gives: square, ``area_per_character`` m² per character, at least 8 m across."""
    side = max(8.0, round((area_per_character * max(int(characters), 1)) ** 0.5, 1))
    return side, side
