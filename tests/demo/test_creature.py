"""The demo creature and its dance loop."""

from __future__ import annotations

import numpy as np
import pytest

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.rig.clip import rest_clip
from drawover.rig.skinning import pose_clip


@pytest.fixture(scope="module")
def creature():
    return build_creature()


def test_creature_counts_and_names(creature) -> None:
    m, sk = creature.mesh, creature.skeleton
    assert m.n_vertices >= 5000
    assert sk.n_nodes >= 15 and np.all(sk.is_joint)
    assert m.bone_index.shape[1] <= 4
    np.testing.assert_allclose(m.bone_weight.sum(axis=1), 1.0, atol=1e-12)
    for name in (
        "head",
        "upper_arm_L",
        "forearm_R",
        "hand_L",
        "thigh_R",
        "shin_L",
        "foot_R",
        "antenna1_L",
        "antenna3_R",
    ):
        sk.index(name)
    # smooth skinning: plenty of vertices are blended between two or more bones
    assert np.mean((m.bone_weight > 0.05).sum(axis=1) >= 2) > 0.2
    # friendly colours: body, belly, eyes and antenna tips are distinct; all in [0, 1]
    assert np.all((m.colors >= 0) & (m.colors <= 1))
    assert len(np.unique(np.round(m.colors[:, :3], 2), axis=0)) >= 5


def test_creature_rest_stands_on_floor_facing_z(creature) -> None:
    X = pose_clip(creature, rest_clip(creature.skeleton))[0]
    np.testing.assert_allclose(X, creature.mesh.positions, atol=1e-9)
    height = X[:, 1].max() - X[:, 1].min()
    assert 1.2 <= height <= 1.6
    assert abs(X[:, 1].min()) < 1e-6
    # eyes (the darkest vertices) are on the front (+Z) of the head
    dark = creature.mesh.colors[:, :3].sum(axis=1) < 0.5
    assert dark.any() and np.all(X[dark, 2] > 0.1) and np.all(X[dark, 1] > 0.9)
    # left joints at +x (the creature faces +Z, +Y up)
    sk = creature.skeleton
    assert sk.rest_translation[sk.index("upper_arm_L"), 0] > 0


def test_dance_loops_and_keeps_feet_above_floor(creature) -> None:
    anim = creature.animation("dance")
    assert abs(anim.duration - 4.0) < 1e-9
    clip = creature.clip("dance", fps=24)
    assert clip.n_frames == 97
    np.testing.assert_allclose(clip.rotation[0], clip.rotation[-1], atol=1e-12)
    np.testing.assert_allclose(clip.translation[0], clip.translation[-1], atol=1e-12)
    X = pose_clip(creature, clip)
    np.testing.assert_allclose(X[0], X[-1], atol=1e-9)
    assert np.mean(X[..., 1] < -0.02) < 0.001
    # the dance moves: the hands travel, the root bounces, the antenna tips swing
    sk = creature.skeleton
    assert np.ptp(clip.translation[:, sk.index("root"), 1]) > 0.02
    assert np.max(np.ptp(X, axis=0)) > 0.4
    # deterministic
    again = dance_animation(sk)
    for a, b in zip(anim.channels, again.channels, strict=True):
        np.testing.assert_array_equal(a.values, b.values)
