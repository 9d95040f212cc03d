"""Foot plants (motion.plants): intervals where a foot stands, on a real clip and on made-up tracks."""

from __future__ import annotations

import numpy as np

from usdinteract.actions.skating import skating_counts
from usdinteract.motion.plants import (
    CONTACT_HEIGHT,
    MIN_PLANT,
    SKATE_SPEED,
    contact_points,
    foot_sides,
    plant_intervals,
    plant_mask,
)


def _track(height: np.ndarray, x: np.ndarray) -> np.ndarray:
    p = np.zeros((len(height), 1, 3))
    p[:, 0, 0], p[:, 0, 1] = x, height
    return p


def test_hysteresis_keeps_a_plant_whole_and_drops_flicker():
    fps = 30.0
    h = np.full(60, 0.2)
    h[10:40] = 0.04
    h[20:23] = 0.06          # a wobble above the contact height, below the exit height: still one plant
    h[50:52] = 0.03          # two frames on the ground: flicker, not a plant
    m = plant_mask(_track(h, np.zeros(60)), fps, [[0]])[:, 0]
    assert plant_intervals(m) == [(10, 39)]
    # sliding at twice the skate speed is no plant, however low
    x = np.arange(60) * 2 * SKATE_SPEED / fps
    assert not plant_mask(_track(np.full(60, 0.01), x), fps, [[0]]).any()


def test_plants_of_a_real_walk(bandai_lib):
    lib = bandai_lib
    name = "walk_normal_001"
    clip = lib.clips[name]
    sides = foot_sides(clip.skeleton)
    assert list(sides) == ["l", "r"]
    m = plant_mask(clip.positions, clip.fps, sides)
    for k, js in enumerate(sides.values()):
        spans = plant_intervals(m[:, k])
        print(f"{name} {list(sides)[k]}: {len(spans)} plants over {clip.num_frames} frames, {m[:, k].mean():.0%}")
        assert len(spans) >= 3 and all(b - a + 1 >= MIN_PLANT for a, b in spans)  # a walk plants each foot often
        h, v = contact_points(clip.positions, js)
        strict = (h < CONTACT_HEIGHT) & (v * clip.fps < SKATE_SPEED)
        # every frame low and slow enough is planted unless it is flicker; plants hold little else
        assert m[strict, k].mean() > 0.9
        assert (h[m[:, k]] < 0.07).all()
    assert not m.all(axis=1).all() and m.any(axis=1).mean() > 0.9  # steps: never both feet up for long
    # the plants hold most of the skating metric's contact frames
    _, contact = skating_counts(clip.positions, clip.fps, list(sides.values()))
    on = np.stack([contact_points(clip.positions, js)[0] for js in sides.values()], axis=1) < CONTACT_HEIGHT
    assert contact > 0 and m[on].mean() > 0.8
