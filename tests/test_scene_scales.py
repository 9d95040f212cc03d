"""The scene writer's joint scales: constant identity, authored once as a default value (not sampled per frame)."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdSkel

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose.scene import Scene, SceneCharacter, Segment
from usdinteract.usd.scene_io import write_scene


@pytest.fixture(scope="module")
def lib():
    return library_from_builtin()


@pytest.fixture(scope="module", params=[True, False], ids=["reused", "baked"])
def written(request, lib, tmp_path_factory):
    # a junction between different units: a blend run in the units timeline
    chars = [SceneCharacter("a", [Segment("builtin_idle", 0, 0.0, 0.0, 0.0), Segment("builtin_walk", 30, 0.4, 0.1, 0.3)]),
             SceneCharacter("b", [Segment("builtin_walk", 0, 2.0, 0.0, 1.0)])]
    scene = Scene(fps=lib.fps, frames=90, characters=chars, events=[])
    path = tmp_path_factory.mktemp("scales") / "SCENE.usda"
    return write_scene(scene, lib, path, reuse=request.param)


def test_scales_are_a_default_not_samples(written):
    for p in written.layers.values():
        layer = Sdf.Layer.FindOrOpen(str(p))
        for spec_path in _anim_specs(layer):
            scales = layer.GetAttributeAtPath(spec_path.AppendProperty("scales"))
            assert not layer.ListTimeSamplesForPath(spec_path.AppendProperty("scales"))
            if p.name.startswith("SCENE_units"):
                assert scales is None   # neither in the clip asset nor the manifest: not sequenced by the clips
            else:
                assert scales is not None and np.array_equal(np.array(scales.default), np.ones((21, 3)))


def test_usdskel_reads_identity_scales_at_every_frame(written):
    stage = Usd.Stage.Open(str(written.root))
    cache = UsdSkel.Cache()
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    assert len(roots) == 2
    for root in roots:
        cache.Populate(UsdSkel.Root(root), Usd.PrimDefaultPredicate)
        skel = next(p for p in Usd.PrimRange(root) if p.IsA(UsdSkel.Skeleton))
        anim = cache.GetSkelQuery(UsdSkel.Skeleton(skel)).GetAnimQuery()
        for t in (0.0, 29.5, 30.0, 31.25, 89.0):
            xf = np.array(anim.ComputeJointLocalTransforms(Usd.TimeCode(t)))
            assert xf.shape == (21, 4, 4)
            # rows of a rotation with unit scale
            assert np.allclose(np.linalg.norm(xf[:, :3, :3], axis=-1), 1.0, atol=1e-5)


def _anim_specs(layer: Sdf.Layer) -> list[Sdf.Path]:
    out = []
    layer.Traverse(Sdf.Path.absoluteRootPath,
                   lambda p: out.append(p) if p.IsPrimPath() and layer.GetPrimAtPath(p).typeName == "SkelAnimation"
                   else None)
    return out
