"""The seed's Eq. 1 score of a candidate patch: density, usage (10 % decay), user preference."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence

import numpy as np

DEFAULT_WEIGHTS = (10.0, 1000.0, 10000.0)  # w_d, w_f, w_u as in the seed
USAGE_DECAY = 0.9                           # f_q *= 0.9 each time another patch is selected

Preferences = dict[str, float] | list[tuple[float, dict[str, float]]]


def preference_schedule(prefer: Preferences | None) -> list[tuple[float, dict[str, float]]]:
    """Normalise ``prefer`` to time-sorted (time_s, {action: weight}) steps."""
    if not prefer:
        return [(0.0, {})]
    if isinstance(prefer, dict):
        return [(0.0, dict(prefer))]
    steps = sorted(((float(t), dict(p)) for t, p in prefer), key=lambda s: s[0])
    if steps[0][0] > 0.0:
        steps.insert(0, (0.0, {}))
    return steps


class Scorer:
    """S(p) = w_d s_d + w_f s_f + w_u s_u over ``n`` patches with action label sets ``actions``.

    s_u is the largest preference weight among the patch's actions (0 when none
    is preferred), so with unit weights it is the seed's 0/1 indicator.
    """

    def __init__(self, actions: Sequence[frozenset[str]], weights: Sequence[float] = DEFAULT_WEIGHTS,
                 prefer: Preferences | None = None) -> None:
        self.actions = list(actions)
        self.weights = tuple(float(w) for w in weights)
        self.usage = np.zeros(len(self.actions))
        self._usage_score: np.ndarray | None = None    # s_f as of the last select (None: to compute)
        self.set_preferences(prefer)

    def set_preferences(self, prefer: Preferences | None, now: float = 0.0) -> None:
        """Replace the preferences from time ``now`` on (a dict or a schedule of (time_s, dict) steps)."""
        steps = preference_schedule(prefer)
        if now > 0.0 and hasattr(self, "_steps"):
            kept = [s for s in self._steps if s[0] < now]
            steps = kept + [(max(now, t), p) for t, p in steps]
        self._steps = steps
        self._times = [s[0] for s in steps]
        self._su_cache: dict[int, np.ndarray] = {}

    def _step_at(self, t: float) -> int:
        return max(0, bisect_right(self._times, t) - 1)

    def preference(self, t: float) -> np.ndarray:
        """s_u of every patch at scene time ``t`` (s)."""
        k = self._step_at(t)
        if k not in self._su_cache:
            pref = self._steps[k][1]
            self._su_cache[k] = np.array([max([pref.get(a, 0.0) for a in acts] + [0.0]) for acts in self.actions])
        return self._su_cache[k]

    def usage_score(self) -> np.ndarray:
        """s_f = 1 - min(f_p, 1) (read only: kept until the next :meth:`select`)."""
        if self._usage_score is None:
            self._usage_score = 1.0 - np.minimum(self.usage, 1.0)
            self._usage_score.flags.writeable = False
        return self._usage_score

    def score(self, patches: np.ndarray, density: np.ndarray, t: float) -> np.ndarray:
        """Eq. 1 for candidate ``patches`` (indices) with ``density`` characters near where each plays."""
        wd, wf, wu = self.weights
        p = np.asarray(patches, dtype=np.int64)
        return wd / (np.asarray(density, float) + 1.0) + wf * self.usage_score()[p] + wu * self.preference(t)[p]

    def select(self, patch: int) -> None:
        """Record that ``patch`` was used: its f_p grows by one, every other decays by 10 %."""
        self.usage *= USAGE_DECAY
        self.usage[patch] = self.usage[patch] / USAGE_DECAY + 1.0
        self._usage_score = None
