"""The three grasp metrics on hand-made cases, and the protocol's bookkeeping."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from graff.evaluation import metrics
from graff.evaluation.protocol import (
    EvalConfig,
    evaluate,
    evenly_spread_yaws,
    mean_and_std_over_runs,
    protocol_yaws,
)


def outcome(success=True, stable=True, functional=True, distance=0.03):
    return metrics.EpisodeOutcome(
        object="mug",
        yaw=0.0,
        seed=0,
        success=success,
        stable=stable,
        functional=functional,
        held_steps=200 if success else 0,
        total_held_steps=200 if success else 0,
        affordance_distance=distance,
        return_=1.0,
        unstable=False,
    )


def test_success_needs_the_last_50_steps_held():
    assert metrics.grasp_success([False] * 150 + [True] * 50)
    assert not metrics.grasp_success([False] * 151 + [True] * 49)
    dropped_after_30 = [False] * 100 + [True] * 30 + [False] * 70
    assert not metrics.grasp_success(dropped_after_30)
    assert not metrics.grasp_success([True] * 49)


def test_functionality_needs_success_and_a_close_affordance():
    assert metrics.grasp_functional(True, 0.03, threshold=0.06)
    assert not metrics.grasp_functional(True, 0.09, threshold=0.06)  # non-functional part
    assert not metrics.grasp_functional(False, 0.01, threshold=0.06)
    assert not metrics.grasp_functional(True, math.nan, threshold=0.06)  # no ground truth


def test_summary_rates():
    rows = [
        outcome(),
        outcome(functional=False, distance=0.1),
        outcome(False, False, False),
        outcome(False, False, False),
    ]
    summary = metrics.summarise(rows)
    assert summary.episodes == 4
    assert summary.success == 0.5 and summary.stability == 0.5
    assert summary.functionality == 0.5  # among successful grasps
    assert summary.functional_grasps == 0.25
    assert summary.final_affordance_distance == pytest.approx(np.mean([0.03, 0.1, 0.03, 0.03]))
    with pytest.raises(ValueError, match="no episodes"):
        metrics.summarise([])


def test_yaws_spread_evenly_over_0_to_180():
    yaws = evenly_spread_yaws(100)
    assert yaws[0] == 0 and yaws[-1] == 180 and len(yaws) == 100
    assert np.allclose(np.diff(yaws), 180 / 99)


def test_protocol_yaws_spread_over_each_objects_own_range():
    from graff.objects.registry import resolve_object

    mug = resolve_object("mug")
    assert tuple(mug.yaw_range_deg) == (180.0, 360.0)  # its handle turned towards the hand
    assert protocol_yaws(mug, 3).tolist() == [180.0, 270.0, 360.0]
    assert protocol_yaws(mug, 3, override=(0.0, 90.0)).tolist() == [0.0, 45.0, 90.0]


def test_mean_and_std_over_runs():
    runs = [{"mean": {"episodes": 10, "success": 0.2}}, {"mean": {"episodes": 10, "success": 0.4}}]
    result = mean_and_std_over_runs(runs)
    assert result["success"]["mean"] == pytest.approx(0.3)
    assert result["success"]["std"] == pytest.approx(0.1)


def test_bad_protocol_settings():
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        EvalConfig(episodes=0)


def test_a_bad_object_name_fails_before_any_episode_runs():
    made = []

    def make_policy(env):
        made.append(env)
        raise AssertionError("no episode should start")

    with pytest.raises(ValueError, match="unknown object 'mgu'"):
        evaluate(make_policy, ["mug", "mgu"], config=EvalConfig(episodes=1), progress=False)
    assert made == []


def test_mean_over_objects_leaves_unmeasured_functionality_out():
    measured = metrics.summarise([outcome(), outcome(functional=False, distance=0.1)])
    failed = metrics.summarise([outcome(False, False, False)])
    mean = metrics.mean_metrics([measured, failed])
    assert mean.episodes == 3 and mean.success == pytest.approx(0.5)
    assert mean.functionality == measured.functionality == 0.5
    assert metrics.mean_metrics([failed]).functionality is None
    assert set(mean.as_dict()) == {
        "episodes", "success", "stability", "functionality", "functional_grasps",
        "final_affordance_distance", "unstable", "mean_held_steps", "holding_at_all",
        "contact_on_affordance", "contact_functionality", "affordance_point_error",
        "affordance_region_miss",
    }  # fmt: skip
    assert measured.mean_held_steps == 200 and measured.holding_at_all == 1.0
    assert mean.mean_held_steps == 100 and mean.holding_at_all == 0.5


def test_functionality_is_not_measured_without_a_true_affordance_region():
    # an object without a contact map: the true distance is NaN, so no grasp is judged
    unknown = [outcome(functional=False, distance=float("nan")) for _ in range(3)]
    row = metrics.summarise(unknown)
    assert row.success == 1.0 and row.functionality is None
    assert metrics.summarise([outcome(), *unknown[:1]]).functionality == 1.0


def test_affordance_point_gaps_are_averaged_where_measured():
    def gaps(error, miss, **kwargs):
        base = outcome(**kwargs)
        return dataclasses.replace(base, affordance_point_error=error, affordance_region_miss=miss)

    rows = [
        gaps(0.01, 0.02),
        gaps(0.03, 0.04, success=False, stable=False, functional=False),
        gaps(math.nan, math.nan),  # no contact map
        outcome(),  # a journal written before the measure
    ]
    summary = metrics.summarise(rows)
    assert summary.affordance_point_error == pytest.approx(0.02)
    assert summary.affordance_region_miss == pytest.approx(0.03)
    unmeasured = metrics.summarise([outcome()])
    assert unmeasured.affordance_point_error is None and unmeasured.affordance_region_miss is None
    mean = metrics.mean_metrics([summary, unmeasured])
    assert mean.affordance_point_error == pytest.approx(0.02)
    assert mean.affordance_region_miss == pytest.approx(0.03)
