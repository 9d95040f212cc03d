"""motion.ik on many frames at once: leg kinematics as forward kinematics gives them, place_feet per frame."""

from __future__ import annotations

import numpy as np

from usdinteract.motion.fk import forward_kinematics
from usdinteract.motion.ik import leg_chains, limb_kinematics, place_feet


def _walk(builtin_lib):
    clip = builtin_lib.unit_motion(builtin_lib.unit("builtin_walk"))
    return clip.skeleton, clip.rotations, clip.translations


def test_limb_kinematics_is_forward_kinematics_on_the_legs(builtin_lib):
    sk, rot, tr = _walk(builtin_lib)
    legs = [j for c in leg_chains(sk).values() for j in c]
    gq, gp = limb_kinematics(sk, rot, tr, legs)
    fq, fp = forward_kinematics(sk, rot, tr)
    assert np.abs(gq[:, legs] - fq[:, legs]).max() < 1e-12 and np.abs(gp[:, legs] - fp[:, legs]).max() < 1e-12
    head = sk.roles["head"]
    assert head not in legs and not gp[:, head].any()   # joints off the legs' chains are not computed


def test_place_feet_solves_stretches_together_as_each_alone(builtin_lib):
    sk, rot, tr = _walk(builtin_lib)
    _, gp = forward_kinematics(sk, rot, tr)
    gq, _ = forward_kinematics(sk, rot, tr)
    chains = leg_chains(sk)
    # feet pushed 4 cm forward and 2 cm down where they stand, the hips lowered up to 3 cm: two stretches
    targets = {s: (gp[:, f] + [0.0, -0.02, 0.04], gq[:, f]) for s, (_, _, f) in chains.items()}
    drop = -0.03 * np.sin(np.linspace(0.0, np.pi, len(rot)))
    cut = len(rot) // 2
    parts = [slice(0, cut), slice(cut, len(rot))]
    alone = [place_feet(sk, rot[p], tr[p], {s: (t[0][p], t[1][p]) for s, t in targets.items()}, drop=drop[p])
             for p in parts]
    bones = {}
    for s, (_, k, f) in chains.items():
        mean = [np.concatenate([np.full(p.stop - p.start, np.linalg.norm(tr[p, j], axis=-1).mean()) for p in parts])
                for j in (k, f)]
        bones[s] = (mean[0], mean[1])
    together = place_feet(sk, rot, tr, targets, drop=drop, bones=bones)
    for a, b in zip(together, (np.concatenate([x[i] for x in alone]) for i in range(2)), strict=True):
        assert np.abs(a - b).max() < 1e-12
    # and the feet are where they were asked to be (the walk's legs reach them: no soft straightening)
    _, placed = forward_kinematics(sk, *together)
    miss = max(np.linalg.norm(placed[:, f] - targets[s][0], axis=-1).max() for s, (_, _, f) in chains.items())
    print(f"feet {miss * 1000:.2f} mm from their targets")
    assert miss < 0.01, miss
