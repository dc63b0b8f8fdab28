"""Policies named on the command line or in a grid: a trained run, the expert, or random.

This sits above ``evaluation`` and ``baselines``: the evaluation protocol evaluates whatever
policy factory it is given and knows nothing of where policies come from.
"""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym

from graff.evaluation.protocol import PolicyFactory
from graff.sim.policy import FunctionPolicy, Policy


def policy_factory(spec: str, deterministic: bool = True) -> tuple[PolicyFactory, dict[str, Any]]:
    """A policy factory and its training env options from ``spec``.

    ``spec`` is a run directory or checkpoint (a trained PPO policy), ``expert`` (the
    scripted expert) or ``random``.
    """
    if spec == "expert":
        from graff.baselines.expert import ScriptedExpert

        return ScriptedExpert, {}
    if spec == "random":

        def random_policy(env: gym.Env) -> Policy:
            space = env.action_space
            space.seed(0)
            return FunctionPolicy(lambda obs: space.sample())

        return random_policy, {}
    from graff.policy.agent import TrainedPolicy

    trained = TrainedPolicy(spec, deterministic=deterministic)

    def make(env: gym.Env) -> Policy:
        trained.check_compatible(cast(gym.spaces.Dict, env.observation_space))
        return trained

    return make, trained.env_options
