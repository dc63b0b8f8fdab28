"""GRAFF's three grasp metrics (Sec. IV) as small functions on an episode's record.

- **Success**: the object is held (:func:`graff.sim.task.is_held`) for the last 50 of the
  200 steps (:func:`graff.sim.task.episode_success`).
- **Stability**: after the episode, a force (default 1 N) pushes the object along each of
  six orthogonal directions for 50 steps; the grasp is stable if it holds through all six.
  Two protocols (:data:`STABILITY_PROTOCOLS`): ``frozen`` (the paper's text: controls held,
  each push from the end-of-episode state) and ``policy`` (the authors' code: the policy
  keeps acting, the six pushes one after another).
- **Functionality**: a successful grasp whose hand points lie within a Chamfer-distance
  threshold of the ground-truth affordance region.
- **Contact on the affordance region** (beside functionality, which a grasp next to the
  functional part passes): the share of the hand's contact force on the region at the end
  of the episode (:mod:`graff.evaluation.contacts`), and the share of successful grasps
  where most of it is.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from graff.evaluation.contacts import MOST_OF_THE_FORCE
from graff.sim.task import HOLD_STEPS  # noqa: F401  (the success metric's names, defined there)
from graff.sim.task import episode_success as grasp_success  # noqa: F401

PERTURBATION_FORCE_N = 1.0
PERTURBATION_STEPS = 50
FUNCTIONAL_DISTANCE_M = 0.06
"""Default Chamfer-distance threshold (m) of the functionality metric (configurable)."""


STABILITY_PROTOCOLS = ("frozen", "policy")


def grasp_functional(success: bool, affordance_distance: float, threshold: float) -> bool:
    """True for a successful grasp within ``threshold`` of the true affordance region.

    A NaN distance (object without a ground-truth contact map) is never functional.
    """
    return bool(success and np.isfinite(affordance_distance) and affordance_distance <= threshold)


@dataclass(frozen=True)
class EpisodeOutcome:
    """What one evaluation episode measured."""

    object: str
    yaw: float
    seed: int
    success: bool
    stable: bool
    functional: bool
    held_steps: int
    """Consecutive held steps at the end of the episode."""
    total_held_steps: int
    """Steps the object was held anywhere in the episode (progress short of success)."""
    affordance_distance: float
    return_: float
    unstable: bool
    affordance_contact_share: float | None = None
    """Share of the hand's contact force on the affordance region at the end of the episode
    (0 without contact; NaN without a contact map; None: not measured, as in journals
    written before the measure)."""
    failure: str | None = None
    """Why the episode failed (:data:`graff.evaluation.failures.FAILURE_REASONS`); None for a
    success, and in journals written before the reasons were recorded."""
    plan: str | None = None
    """How a planning policy chose the episode's grasp (the scripted expert's
    :data:`~graff.baselines.expert.controller.PLAN_STATUSES`); None for learned policies."""
    affordance_point_error: float | None = None
    """Mean distance (m) of the policy's affordance points at reset from the true affordance
    region (0 for ground-truth points; NaN without points or a contact map; None: not
    measured, as in journals written before the measure)."""
    affordance_region_miss: float | None = None
    """Mean distance (m) of the true region's points from the nearest affordance point: how
    much of the region the points leave uncovered (NaN/None as above)."""

    def as_row(self) -> dict:
        row = dict(self.__dict__)
        row["return"] = row.pop("return_")
        return row

    @classmethod
    def from_row(cls, row: dict) -> EpisodeOutcome:
        """The outcome an :meth:`as_row` dict describes."""
        fields = dict(row)
        fields["return_"] = fields.pop("return")
        return cls(**fields)


@dataclass(frozen=True)
class GraspMetrics:
    """Rates over a set of episodes (one object's, or a mean over objects).

    ``success`` and ``stability`` are shares of all episodes; ``functionality`` is the share
    of successful grasps that are functional (None, not measured, when none succeeded or the
    object has no true affordance region), and
    ``functional_grasps`` the share of all episodes that are functional grasps; ``unstable``
    the share of episodes a simulation instability ended. ``mean_held_steps`` (steps held
    anywhere in an episode) and ``holding_at_all`` (the share of episodes that held the
    object at some step) show progress short of success. ``contact_on_affordance`` is the
    mean share of the hand's contact force on the affordance region over the successful
    grasps and ``contact_functionality`` the share of successful grasps where more than half
    of it is (both None when none succeeded). ``affordance_point_error`` and
    ``affordance_region_miss`` are the means over all episodes of how far the policy's
    affordance points lie from the true region and how far the region lies from them (m;
    None where not measured): how Stage I's points sit on where people hold the object.
    """

    episodes: int
    success: float
    stability: float
    functionality: float | None
    functional_grasps: float
    final_affordance_distance: float
    unstable: float
    mean_held_steps: float
    holding_at_all: float
    contact_on_affordance: float | None = None
    contact_functionality: float | None = None
    affordance_point_error: float | None = None
    affordance_region_miss: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        """The JSON form (the ``per_object`` and ``mean`` rows of ``--json``)."""
        return asdict(self)


def summarise(outcomes: Sequence[EpisodeOutcome]) -> GraspMetrics:
    """The rates of :class:`GraspMetrics` over one object's episodes."""
    n = len(outcomes)
    if n == 0:
        raise ValueError("no episodes to summarise")
    successes = sum(o.success for o in outcomes)
    functional = sum(o.functional for o in outcomes)
    # Functionality needs the true affordance region: not measured (None) without one.
    judged = sum(o.success and bool(np.isfinite(o.affordance_distance)) for o in outcomes)
    shares = [
        share
        for o in outcomes
        if o.success and (share := o.affordance_contact_share) is not None and np.isfinite(share)
    ]
    return GraspMetrics(
        episodes=n,
        success=successes / n,
        stability=sum(o.stable for o in outcomes) / n,
        functionality=functional / judged if judged else None,
        functional_grasps=functional / n,
        final_affordance_distance=_nanmean([o.affordance_distance for o in outcomes]),
        unstable=sum(o.unstable for o in outcomes) / n,
        mean_held_steps=sum(o.total_held_steps for o in outcomes) / n,
        holding_at_all=sum(o.total_held_steps > 0 for o in outcomes) / n,
        contact_on_affordance=float(np.mean(shares)) if shares else None,
        contact_functionality=(
            float(np.mean([share > MOST_OF_THE_FORCE for share in shares])) if shares else None
        ),
        affordance_point_error=_mean_finite([o.affordance_point_error for o in outcomes]),
        affordance_region_miss=_mean_finite([o.affordance_region_miss for o in outcomes]),
    )


def failure_counts(outcomes: Sequence[EpisodeOutcome]) -> dict[str, int]:
    """How many of the episodes failed for each recorded reason (most frequent first); a
    planner's failures name its plan too (``slip (none_held)``)."""
    counts = Counter(
        o.failure if o.plan in (None, "rehearsed") else f"{o.failure} ({o.plan})"
        for o in outcomes
        if not o.success and o.failure is not None
    )
    return dict(counts.most_common())


def mean_metrics(rows: Sequence[GraspMetrics]) -> GraspMetrics:
    """The mean over objects: episodes summed, each rate averaged over the objects that
    measured it (functionality None where none did)."""
    if not rows:
        raise ValueError("no objects to average")
    measured = [r.functionality for r in rows if r.functionality is not None]
    return GraspMetrics(
        episodes=sum(r.episodes for r in rows),
        success=float(np.mean([r.success for r in rows])),
        stability=float(np.mean([r.stability for r in rows])),
        functionality=float(np.mean(measured)) if measured else None,
        functional_grasps=float(np.mean([r.functional_grasps for r in rows])),
        final_affordance_distance=_nanmean([r.final_affordance_distance for r in rows]),
        unstable=float(np.mean([r.unstable for r in rows])),
        mean_held_steps=float(np.mean([r.mean_held_steps for r in rows])),
        holding_at_all=float(np.mean([r.holding_at_all for r in rows])),
        contact_on_affordance=_mean_measured([r.contact_on_affordance for r in rows]),
        contact_functionality=_mean_measured([r.contact_functionality for r in rows]),
        affordance_point_error=_mean_measured([r.affordance_point_error for r in rows]),
        affordance_region_miss=_mean_measured([r.affordance_region_miss for r in rows]),
    )


def _mean_measured(values: Sequence[float | None]) -> float | None:
    measured = [v for v in values if v is not None]
    return float(np.mean(measured)) if measured else None


def _mean_finite(values: Sequence[float | None]) -> float | None:
    """Mean of the finite values; None when there are none (not measured)."""
    return _mean_measured([v for v in values if v is not None and np.isfinite(v)])


def _nanmean(values: Sequence[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")
