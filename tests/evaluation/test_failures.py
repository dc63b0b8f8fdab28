from __future__ import annotations

import pytest

from graff.evaluation.failures import FAILURE_REASONS, failure_reason
from graff.evaluation.metrics import EpisodeOutcome, failure_counts
from graff.sim import task
from graff.sim.rollout import EpisodeLog

QUIET = {"hand_object_contacts": 0, "grabbed": False, "fell": False, "object_shift": 0.0}
TOUCH = {**QUIET, "hand_object_contacts": 2}
GRIP = {**TOUCH, "grabbed": True}


def _log(steps: list[dict], held: list[bool] | None = None, unstable: bool = False) -> EpisodeLog:
    log = EpisodeLog()
    held = held or [False] * len(steps)
    for info, h in zip(steps, held, strict=True):
        row = {**info, "held": h, "object": "mug", "unstable": unstable}
        row.update(dict.fromkeys(log.terms, 0.0))
        log.add(0.0, row)
    return log


@pytest.mark.parametrize(
    ("steps", "held", "reason"),
    [
        ([QUIET] * 200, None, "missed"),
        ([TOUCH] * 200, None, "no_grip"),
        ([GRIP] * 200, None, "no_lift"),
        ([GRIP] * 200, [False] * 50 + [True] * 100 + [False] * 50, "slip"),
        ([GRIP] * 200, [False] * 160 + [True] * 40, "late"),
        # pushed 4 cm and never gripped: a collision on the approach ...
        ([{**TOUCH, "object_shift": 0.04}] * 200, None, "knocked"),
        # ... the same push, then a grip: the grasp got further, to no_lift ...
        ([{**TOUCH, "object_shift": 0.04}] + [GRIP] * 199, None, "no_lift"),
        # ... and moving it once gripped is what a lift does, not a knock
        ([GRIP] + [{**GRIP, "object_shift": 0.1}] * 199, [False] * 200, "no_lift"),
        ([GRIP] + [{**TOUCH, "object_shift": 0.1}] * 199, None, "no_lift"),
        ([TOUCH] * 199 + [{**TOUCH, "fell": True}], None, "fell"),
    ],
)
def test_failure_reason_names_the_first_missing_stage(steps, held, reason) -> None:
    assert failure_reason(_log(steps, held)) == reason
    assert reason in FAILURE_REASONS


def test_a_success_has_no_failure_reason_and_instability_comes_first() -> None:
    held = [False] * 100 + [True] * 100
    assert failure_reason(_log([GRIP] * 200, held)) is None
    assert failure_reason(_log([GRIP] * 200, held, unstable=True)) == "unstable"
    assert failure_reason(_log([GRIP] * 200, held), hold_steps=150) == "late"
    assert task.HOLD_STEPS == 50


def _outcome(success: bool, failure: str | None, plan: str | None = None) -> EpisodeOutcome:
    return EpisodeOutcome(
        object="mug", yaw=0.0, seed=0, success=success, stable=False, functional=False,
        held_steps=0, total_held_steps=0, affordance_distance=0.1, return_=0.0,
        unstable=False, failure=failure, plan=plan,
    )  # fmt: skip


def test_failure_counts_most_frequent_first_with_the_planners_status() -> None:
    outcomes = [
        _outcome(False, "slip"),
        _outcome(False, "missed"),
        _outcome(False, "missed"),
        _outcome(False, "missed"),
        _outcome(False, "knocked", plan="none_held"),
        _outcome(False, "slip", plan="rehearsed"),
        _outcome(True, None, plan="rehearsed"),
        _outcome(False, None),  # a journal row written before reasons were recorded
    ]
    assert failure_counts(outcomes) == {"missed": 3, "slip": 2, "knocked (none_held)": 1}
    assert next(iter(failure_counts(outcomes))) == "missed"
