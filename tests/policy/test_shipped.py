"""The policies shipped in policies/ load, act, and evaluate as their evaluation.json says."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest

import graff  # noqa: F401
from graff.policy.agent import TrainedPolicy
from graff.policy.folder import LEGACY_FILES, NETWORK_JSON, absent_stage1

POLICIES = Path(__file__).resolve().parents[2] / "policies"
SHIPPED = sorted(p.parent for p in POLICIES.glob("*/policy.json"))


@pytest.mark.parametrize("folder", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_policy_loads_and_acts(folder: Path):
    policy = TrainedPolicy(folder)
    options = dict(policy.env_options)
    if absent_stage1(options):  # the same observations, from the true contact map
        assert (folder / "stage1.json").is_file(), "a predicted-points policy names its Stage I"
        options.update(affordance_source="ground_truth", affordance_checkpoint=None)
    env = gym.make("graff/Grasp-v0", **options)
    policy.check_compatible(env.observation_space)
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(policy.act(obs))
    shipped = json.loads((folder / "policy.json").read_text())
    assert shipped["steps"] > 0 and shipped["seed"] is not None
    env.close()


@pytest.mark.parametrize("folder", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_policy_holds_no_pickle_and_loads_without_unpickling(folder: Path, no_unpickling):
    assert (folder / NETWORK_JSON).is_file()
    assert not [name for name in LEGACY_FILES if (folder / name).exists()]
    with no_unpickling():
        policy = TrainedPolicy(folder)
    assert policy.steps == json.loads((folder / "policy.json").read_text())["steps"]


@pytest.mark.slow
@pytest.mark.parametrize("folder", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_policy_reproduces_its_evaluation(folder: Path):
    from graff.evaluation.protocol import EvalConfig, evaluate
    from graff.experiment.policies import policy_factory

    expected = json.loads((folder / "evaluation.json").read_text())
    make_policy, options = policy_factory(str(folder))
    if absent_stage1(options):
        pytest.skip(f"{options['affordance_checkpoint']} absent: rebuild it (stage1.json)")
    episodes = int(expected["config"]["episodes"])
    result = evaluate(
        make_policy,
        list(options["object"]),
        {k: v for k, v in options.items() if k != "object"},
        EvalConfig(episodes=episodes, seed=int(expected["config"]["seed"])),
        progress=False,
    )
    assert result.mean.success == pytest.approx(expected["mean"]["success"], abs=0.05)
