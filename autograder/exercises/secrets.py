"""The exercises' secret seeds (trusted side only: `references`, and a self-check where the
references can be read): the seeds that draw the ground truth of an exercise's scenes and each
student's variant, kept in the reference outputs, which the sandbox hides."""

from __future__ import annotations

import os
import sys

import numpy as np

from autograder import paths

SCENE_SEED = "truth/scene_seed"
SECRET_REFERENCES = ("perception__segmentation", "perception__icp")  # both keep the scene seed
_fresh_seeds: dict[str, int] = {}  # secret seeds drawn in this process


def secret_seed(key: str, slugs, create: bool = False) -> int | None:
    """The secret seed `key` (e.g. SCENE_SEED): the one drawn in this process, else the one in
    the first of the references `slugs` that holds it, else (with `create`, i.e. when
    `references --inputs` makes the inputs) a new one from the OS's entropy; None if there is
    none (e.g. in the sandbox, where the references are hidden). AUTOGRADER_NEW_SECRETS=1 draws
    a new one even where the references hold one."""
    if key in _fresh_seeds:
        return _fresh_seeds[key]
    if not (create and os.environ.get("AUTOGRADER_NEW_SECRETS")):
        for slug in slugs:
            stored = stored_references(slug)
            if key in stored:
                return int(stored[key])
    if not create:
        return None
    _fresh_seeds[key] = int(np.random.default_rng().integers(1 << 62))
    return _fresh_seeds[key]


def variant_secret() -> int:
    """The secret that the exercises without one of their own draw students' variants from
    (the cabinet scene's seed); RuntimeError where it cannot be read (the sandbox)."""
    seed = secret_seed(SCENE_SEED, SECRET_REFERENCES)
    if seed is None:
        raise RuntimeError(
            "a student's variant is made from a secret seed that only the grader can read "
            "(autograder/references/)"
        )
    return seed


def stored_references(slug: str) -> dict:
    """The references `slug` as stored, or {} where they cannot be read."""
    try:
        with np.load(paths.REFERENCES / f"{slug}.npz", allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError, KeyError):
        return {}


def no_secret_note(exercise: str) -> None:
    print(
        f"Note: {exercise}'s ground truth is secret and cannot be read here, so this "
        "self-check measures against the reference implementation's outputs instead of the "
        "truth; the autograder's scores can differ a little.",
        file=sys.stderr,
    )
