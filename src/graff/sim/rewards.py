"""Reward terms of the grasping task as small pure functions (GRAFF, Sec. III-B).

The env's reward is ``sum(scale[name] * term[name])`` over the named terms: ``success``
and one prior term (``affordance`` for GRAFF, ``com`` for the CoM baseline, none for the
No-Prior baseline). The entropy bonus belongs to the learner.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance between point sets (mean of the two directed means), metres."""
    d = cdist(a, b)
    return 0.5 * float(d.min(axis=1).sum() / len(a) + d.min(axis=0).sum() / len(b))


def success_reward(held: bool) -> float:
    """R_succ: 1 while the hand holds the object (:func:`graff.sim.task.is_held`), else 0."""
    return 1.0 if held else 0.0


def hinge_distance_penalty(distance: float, threshold: float) -> float:
    """``-(distance - threshold)`` beyond the threshold, zero within it (continuous); R_aff
    is this of the hand-to-affordance :func:`chamfer_distance`."""
    return -max(0.0, distance - threshold)


def com_reward(palm: np.ndarray, object_com: np.ndarray, threshold: float) -> float:
    """CoM prior: minus the palm-to-object-centre-of-mass distance, zero within ``threshold``."""
    return hinge_distance_penalty(float(np.linalg.norm(palm - object_com)), threshold)
