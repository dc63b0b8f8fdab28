"""The contact measure: which share of the hand's force lands on the affordance region."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from graff.baselines.expert import ScriptedExpert
from graff.evaluation.contacts import affordance_contact_share, pieces_on_region
from graff.evaluation.metrics import EpisodeOutcome, summarise
from graff.evaluation.protocol import EvalConfig, run_episode


def test_pieces_of_the_functional_part_are_on_the_region(block):
    # The block is two parts: its body (the region) and a cap, each its own pieces.
    labels = pieces_on_region(block)
    assert labels.any() and not labels.all()
    sizes = [np.ptp(np.asarray(p.vertices)[:, 2]) for p in block.pieces]
    assert all(on == (size > 0.05) for on, size in zip(labels, sizes, strict=True))


def test_force_on_the_region_counts_and_off_it_does_not(block):
    labels = pieces_on_region(block)
    body, cap = int(np.flatnonzero(labels)[0]), int(np.flatnonzero(~labels)[0])
    pieces, forces = np.array([body, cap]), np.array([3.0, 1.0])
    assert affordance_contact_share(block, pieces, forces) == pytest.approx(0.75)
    assert affordance_contact_share(block, pieces[1:], forces[1:]) == 0.0
    assert affordance_contact_share(block, np.zeros(0, int), np.zeros(0)) == 0.0


def test_the_expert_holds_the_block_by_its_body(block):
    env = gym.make("graff/Grasp-v0", object=block)
    outcome = run_episode(env, ScriptedExpert(env), 0, 30.0, EvalConfig(stability=False))
    assert outcome.success and outcome.affordance_contact_share > 0.9


def _outcome(success: bool, share: float) -> EpisodeOutcome:
    return EpisodeOutcome(
        object="block", yaw=0.0, seed=0, success=success, stable=success, functional=success,
        held_steps=50, total_held_steps=50, affordance_distance=0.01, return_=1.0,
        unstable=False, affordance_contact_share=share,
    )  # fmt: skip


def test_the_rates_count_successful_grasps_only():
    outcomes = [_outcome(True, 0.9), _outcome(True, 0.2), _outcome(False, 1.0)]
    row = summarise(outcomes)
    assert row.contact_on_affordance == pytest.approx(0.55)
    assert row.contact_functionality == pytest.approx(0.5)
    assert summarise([_outcome(False, 0.9)]).contact_functionality is None


def test_journalled_rows_from_before_the_measure_still_load():
    row = _outcome(True, 0.5).as_row()
    del row["affordance_contact_share"]
    assert EpisodeOutcome.from_row(row).affordance_contact_share is None
    assert summarise([EpisodeOutcome.from_row(row)]).contact_on_affordance is None
