"""Shared pieces of the ground-truth case tests (``test_auto_correspond``, ``test_auto_end_to_end``,
``test_correspondence_e2e``): the characters' loaders, and one drawn case of
:func:`drawover.demo.ground_truth.make_case` set up for the pipeline. A plain helper module, not a test.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.demo.ground_truth import case_drawing, make_case
from drawover.io.load import load_character
from drawover.view.sequence import clip_camera

# the demo creature's true pose offset in the cases that change three joints a little
CREATURE_JOINTS = {"antenna1_L": (0.0, 0.0, 0.5), "antenna2_R": (0.0, 0.0, -0.4), "thigh_L": (0.6, 0.0, 0.2)}


def dancing_creature(assets: Path | None = None):
    """The demo creature with the dance as its clip 0 (``assets`` is not needed: a loader like the others)."""
    c = build_creature()
    return dataclasses.replace(c, animations=(dance_animation(c.skeleton),))


def asset(rel: str):
    """A loader of the shared asset ``rel``: ``assets -> character``."""
    return lambda assets: load_character(assets / rel)


@dataclasses.dataclass
class CaseSetup:
    """One ground-truth case, drawn (:func:`~drawover.demo.ground_truth.case_drawing`) and written to files."""

    name: str
    character: object
    clip: object
    camera: object
    case: object
    drawing: object
    files: dict
    te: int

    @property
    def png(self) -> Path:
        return self.files["png"]


def draw_case(cls, name, character, clip_id, te, joints, out, size=(640, 480), **extra):
    """``cls`` (a :class:`CaseSetup`) for ``character``'s clip ``clip_id`` (24 fps) at frame ``te`` (None: the
    middle) with the true pose offset ``joints`` and make_case's default image-plane change, drawn with seed 7
    and written into the folder ``out``; ``extra``: the fields ``cls`` adds."""
    clip = character.clip(clip_id, 24)
    te = clip.n_frames // 2 if te is None else te
    cam = clip_camera(character, clip, "auto", *size)
    case = make_case(character, clip, cam, te, 8, 10, joints)
    d = case_drawing(character, case, seed=7)
    files = d.write(out, f"f{te:04d}")
    return cls(name, character, clip, cam, case, d, files, te, **extra)
