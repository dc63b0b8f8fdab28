"""DAPG (Rajeswaran et al., RSS 2018): behaviour cloning, then demo-augmented policy gradient.

The same network (:data:`graff.policy.network.POLICY_KWARGS`), env and run layout as
:mod:`graff.policy.train`, so ``TrainedPolicy(run)`` and ``graff evaluate RUN`` work as for
any other method. One run is one policy, usually for one object.

1. **Observation normaliser**: VecNormalize's statistics are fitted on the demonstrations'
   observations and then frozen, so behaviour cloning, the demo term and the RL phase all
   see the same inputs.
2. **Behaviour cloning** (:func:`behaviour_cloning`): maximise the log-likelihood of the
   demo actions under the policy's Gaussian (this fits the mean and the std). Every demo
   batch, here and in the demo term below, gets Gaussian noise on its normalised
   observations (``obs_noise``): 25 clean demonstrations alone give a policy that drifts
   off them within tens of steps. Demos recorded with action noise (DART, ``graff demos
   record --action-noise 0.03``) need less observation noise and give a cloned policy whose
   own Gaussian samples still succeed, which the RL phase needs (the README's DAPG row has
   the measurements).
3. **Fine-tuning** (:class:`DAPG`): DAPG used natural policy gradient; here it is PPO whose
   loss gets, per minibatch, the demo term ``w_k * NLL_demo`` with
   ``NLL_demo = -mean log pi(a_demo | s_demo)`` over a minibatch of demo pairs and
   ``w_k = lambda0 * lambda1**k * max|A|`` at PPO iteration (rollout) ``k``. As in DAPG the
   weight scales with the advantages; ``A`` are the minibatch's advantages exactly as they
   enter PPO's surrogate (normalised per minibatch), so the demo term keeps the same size
   relative to the surrogate whatever the reward scale.

A run with ``total_steps = 0`` is behaviour cloning alone.
"""

from __future__ import annotations

import csv
import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBufferSamples
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.utils import explained_variance, set_random_seed
from stable_baselines3.common.vec_env import VecNormalize
from torch.nn import functional as F

from graff.baselines.dapg_config import DEMO_OBS_NOISE, BCConfig, DAPGConfig
from graff.baselines.demos import Demos
from graff.io import atomic_write, write_json
from graff.io import versions as package_versions
from graff.policy.config import TrainConfig, env_options
from graff.policy.train import learn, make_vec_env, normalize_observations, ppo_kwargs

DemoBatch = tuple[dict[str, np.ndarray], np.ndarray]
"""Normalised observations (per stream, (B, ...)) and actions (B, A)."""


@dataclass
class DemoData:
    """Demonstration pairs as the policy sees them: normalised observations, actions.

    ``obs_noise`` is the std of the Gaussian noise :meth:`batch` adds to the non-image
    observations, so the policy also answers states a little off the demos.
    """

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    obs_noise: float = 0.0

    def __len__(self) -> int:
        return len(self.actions)

    def batch(self, indices: np.ndarray, rng: np.random.Generator) -> DemoBatch:
        """The pairs at ``indices``, their observations perturbed with noise from ``rng``."""
        observations = {}
        for key, value in self.observations.items():
            value = value[indices]
            if self.obs_noise > 0 and key != "image":
                value = value + rng.normal(0.0, self.obs_noise, value.shape).astype(value.dtype)
            observations[key] = value
        return observations, self.actions[indices]


def fit_normalizer(venv: VecNormalize, observations: dict[str, np.ndarray]) -> None:
    """Set ``venv``'s observation statistics from the demos' observations and freeze them."""
    if venv.norm_obs:
        assert venv.norm_obs_keys is not None  # VecNormalize sets them with norm_obs
        for key in venv.norm_obs_keys:
            rms = RunningMeanStd(shape=observations[key].shape[1:])
            rms.update(observations[key])
            venv.obs_rms[key] = rms
    venv.training = False


def demo_log_prob(policy: ActorCriticPolicy, batch: DemoBatch) -> th.Tensor:
    """log pi(a | s) per demo pair (summed over the action dimensions)."""
    observations, actions = batch
    obs = policy.obs_to_tensor(observations)[0]
    return policy.get_distribution(obs).log_prob(th.as_tensor(actions, device=policy.device))


def behaviour_cloning(
    policy: ActorCriticPolicy, demos: DemoData, config: BCConfig, seed: int = 0
) -> list[float]:
    """Maximise the demo actions' log-likelihood; returns each epoch's mean demo NLL.

    The NLL is over the (noisy) batches of :meth:`DemoData.batch`.
    """
    rng = np.random.default_rng(seed)
    optimizer = th.optim.Adam(policy.parameters(), lr=config.learning_rate)
    policy.set_training_mode(True)
    history = []
    for _ in range(config.epochs):
        order = rng.permutation(len(demos))
        losses = []
        for start in range(0, len(order), config.batch_size):
            batch = demos.batch(order[start : start + config.batch_size], rng)
            loss = -demo_log_prob(policy, batch).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
        history.append(float(np.mean(losses)))
    return history


class DAPG(PPO):
    """PPO with DAPG's decaying demo term in every minibatch's loss (module docstring).

    Args:
        *args, **kwargs: as for :class:`~stable_baselines3.PPO` (no ``clip_range_vf`` and no
            ``target_kl``).
        demos: the demonstration pairs, normalised as the env's observations are.
        dapg: weight schedule and demo minibatch size.
    """

    def __init__(self, *args: Any, demos: DemoData, dapg: DAPGConfig, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.clip_range_vf is not None or self.target_kl is not None:
            raise ValueError("DAPG supports neither clip_range_vf nor target_kl")
        self.demos = demos
        self.dapg = dapg
        self._demo_rng = np.random.default_rng(self.seed)

    def _excluded_save_params(self) -> list[str]:
        # model.zip stays a plain PPO policy file (TrainedPolicy loads it with PPO.load).
        return [*super()._excluded_save_params(), "demos", "dapg", "_demo_rng"]

    def sample_demos(self) -> DemoBatch:
        size = self.dapg.demo_batch_size or self.batch_size
        indices = self._demo_rng.integers(len(self.demos), size=size)
        return self.demos.batch(indices, self._demo_rng)

    def minibatch_loss(
        self,
        rollout: RolloutBufferSamples,
        clip_range: float,
        iteration: int,
        demos: DemoBatch | None,
    ) -> tuple[th.Tensor, dict[str, float]]:
        """PPO's loss on a rollout minibatch, plus ``w_k * NLL_demo`` when ``demos`` is given.

        Returns the loss and its terms for logging (``demo_weight`` and ``demo_nll`` with
        demos).
        """
        values, log_prob, entropy = self.policy.evaluate_actions(
            rollout.observations, rollout.actions
        )
        advantages = rollout.advantages
        if self.normalize_advantage and len(advantages) > 1:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        log_ratio = log_prob - rollout.old_log_prob
        ratio = th.exp(log_ratio)
        clipped = th.clamp(ratio, 1 - clip_range, 1 + clip_range)
        policy_loss = -th.min(advantages * ratio, advantages * clipped).mean()
        value_loss = F.mse_loss(rollout.returns, values.flatten())
        assert entropy is not None  # Gaussian actions: the entropy is analytic
        entropy_loss = -entropy.mean()
        loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
        terms = {
            "policy_gradient_loss": policy_loss.item(),
            "value_loss": value_loss.item(),
            "entropy_loss": entropy_loss.item(),
            "approx_kl": th.mean(th.exp(log_ratio) - 1 - log_ratio).item(),
            "clip_fraction": th.mean((th.abs(ratio - 1) > clip_range).float()).item(),
        }
        if demos is not None:
            weight = self.dapg.weight(iteration, advantages.abs().max().item())
            demo_nll = -demo_log_prob(self.policy, demos).mean()
            loss = loss + weight * demo_nll
            terms.update(demo_weight=weight, demo_nll=demo_nll.item())
        return loss, terms

    def train(self) -> None:
        """One PPO update (``n_epochs`` passes over the rollout) with the demo term."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        # SB3 annotates clip_range as float | Schedule; _setup_model makes it a Schedule.
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        iteration = self._n_updates // self.n_epochs
        logged: dict[str, list[float]] = defaultdict(list)
        for _ in range(self.n_epochs):
            for rollout in self.rollout_buffer.get(self.batch_size):
                loss, terms = self.minibatch_loss(
                    rollout, clip_range, iteration, self.sample_demos()
                )
                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                for name, value in terms.items():
                    logged[name].append(value)
            self._n_updates += 1
        for name, values in logged.items():
            self.logger.record(f"train/{name}", float(np.mean(values)))
        buffer = self.rollout_buffer
        self.logger.record(
            "train/explained_variance",
            explained_variance(buffer.values.flatten(), buffer.returns.flatten()),
        )
        self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/clip_range", clip_range)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")


def train_dapg(
    demos: Demos,
    config: TrainConfig,
    run: str | Path,
    bc: BCConfig | None = None,
    dapg: DAPGConfig | None = None,
    obs_noise: float = DEMO_OBS_NOISE,
    progress: bool = True,
) -> Path:
    """Behaviour cloning on ``demos``, then DAPG for ``config.ppo.total_steps`` env steps.

    Uses the demos of ``config.objects`` only; they must fit the env that ``config``
    describes (:class:`~graff.baselines.demos.DemoMismatchError` otherwise).
    ``obs_noise`` is :class:`DemoData`'s. ``run`` gets the layout of
    :func:`graff.policy.train.train` plus ``bc.csv`` (demo NLL per BC epoch).
    Returns the path of the final ``model.zip``.
    """
    bc, dapg, run = bc or BCConfig(), dapg or DAPGConfig(), Path(run)
    if (run / "config.json").exists():
        raise FileExistsError(f"{run}: already holds a run")
    recorded = demos.for_objects(config.objects)
    set_random_seed(config.seed)
    venv = normalize_observations(make_vec_env(config), config)
    try:
        recorded.check_compatible(
            cast(spaces.Dict, venv.observation_space),
            cast(spaces.Box, venv.action_space),
            config.prior,
        )
    except ValueError:
        venv.close()
        raise
    observations, actions = recorded.flatten()
    fit_normalizer(venv, observations)
    normalized = cast(dict[str, np.ndarray], venv.normalize_obs(observations))  # dict in, dict out
    data = DemoData(normalized, actions, obs_noise)
    run.mkdir(parents=True, exist_ok=True)
    write_json(
        run / "config.json",
        {
            "method": "dapg" if config.ppo.total_steps > 0 else "bc",
            "train": config.to_dict(),
            "env_options": env_options(config),
            "seed": config.seed,
            "bc": asdict(bc),
            "dapg": asdict(dapg),
            "demos": {
                "path": str(recorded.path),
                "episodes": len(recorded.episodes),
                "pairs": len(data),
                "obs_noise": obs_noise,
            },
            "versions": package_versions(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
    model = DAPG("MultiInputPolicy", venv, demos=data, dapg=dapg, **ppo_kwargs(config, run))
    history = behaviour_cloning(model.policy, data, bc, seed=config.seed)
    _write_bc_log(run / "bc.csv", history)
    return learn(model, config, run, progress, reset=True)


def _write_bc_log(path: Path, history: list[float]) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(("epoch", "demo_nll"))
            writer.writerows(enumerate(history, start=1))

    atomic_write(path, write)
