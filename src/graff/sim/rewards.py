"""Reward terms of the grasping task as small pure functions (GRAFF, Sec. III-B).

The env's reward is ``sum(scale[name] * term[name])`` over the named terms: ``success``
and one prior term (``affordance`` for GRAFF, ``com`` for the CoM baseline, none for the
No-Prior baseline). The entropy bonus belongs to the learner.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


def directed_distances(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """The two directed means between point sets (metres): from each point of ``a`` to its
    nearest in ``b``, and from each point of ``b`` to its nearest in ``a``."""
    if len(a) == 0 or len(b) == 0:
        raise ValueError("directed_distances: needs at least one point in each set")
    d = cdist(a, b)
    return float(d.min(axis=1).sum() / len(a)), float(d.min(axis=0).sum() / len(b))


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance between point sets (mean of the two directed means), metres."""
    a_to_b, b_to_a = directed_distances(a, b)
    return 0.5 * (a_to_b + b_to_a)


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
