"""The evaluation protocol (GRAFF, Sec. IV), for any policy: learned, scripted or random.

Per object: ``episodes`` episodes with yaws spread evenly over the object's own yaw range
(or the ``yaw_range_deg`` override), deterministic actions, then success, stability and
functionality (see :mod:`graff.evaluation.metrics`).
Conditions are environment options: noisy sensing/actuation (``noise="paper"``), a mass x
scale grid, novel objects with the ``predicted`` affordance source.
"""

from __future__ import annotations

import csv
import itertools
import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import graff  # noqa: F401  (registers graff/Grasp-v0)
from graff.evaluation import metrics
from graff.evaluation.contacts import grasp_contact_share
from graff.evaluation.failures import failure_reason
from graff.evaluation.journal import EpisodeJournal
from graff.evaluation.stability import stability_test, stability_test_with_policy
from graff.io import atomic_write, command_line, write_json
from graff.objects.asset import ObjectAsset
from graff.objects.registry import resolve_object
from graff.sim import task
from graff.sim.config import reset_yaw_range
from graff.sim.policy import Policy
from graff.sim.rollout import rollout

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

logger = logging.getLogger(__name__)

PolicyFactory = Callable[[gym.Env], Policy]
"""Builds a policy for an env (scripted policies need the env's privileged state)."""


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation protocol settings (the paper's defaults).

    Attributes:
        episodes: episodes per object.
        seed: seed of the first episode (episode k uses seed + k).
        hold_steps: final steps the object must be held for a success.
        force: push of the stability test in N.
        perturb_steps: steps of each of the six pushes.
        functional_threshold: Chamfer distance (m) below which a successful grasp is
            functional.
        stability: run the stability test after each successful grasp.
    """

    episodes: int = 100
    seed: int = 0
    hold_steps: int = task.HOLD_STEPS
    force: float = metrics.PERTURBATION_FORCE_N
    perturb_steps: int = metrics.PERTURBATION_STEPS
    functional_threshold: float = metrics.FUNCTIONAL_DISTANCE_M
    stability: bool = True
    stability_protocol: str = "frozen"
    """``frozen`` (controls held, each push from the end state: the paper's text) or
    ``policy`` (the policy keeps acting through the six pushes in turn: the authors' code)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.stability_protocol not in metrics.STABILITY_PROTOCOLS:
            allowed = ", ".join(metrics.STABILITY_PROTOCOLS)
            raise ValueError(
                f"unknown stability_protocol {self.stability_protocol!r}; allowed: {allowed}"
            )
        if self.force < 0 or self.perturb_steps < 1 or self.hold_steps < 1:
            raise ValueError("force must be >= 0; perturb_steps and hold_steps >= 1")


@dataclass
class Evaluation:
    """What :func:`evaluate` measured: per-object and mean metrics, and every episode."""

    per_object: dict[str, metrics.GraspMetrics]
    mean: metrics.GraspMetrics
    episodes: list[metrics.EpisodeOutcome]
    config: EvalConfig
    env_options: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The JSON form written by ``--out`` and printed by ``--json``."""
        return {
            "per_object": {name: row.as_dict() for name, row in self.per_object.items()},
            "mean": self.mean.as_dict(),
            "failures": {
                name: metrics.failure_counts([o for o in self.episodes if o.object == name])
                for name in self.per_object
            },
            "episodes": [outcome.as_row() for outcome in self.episodes],
            "config": asdict(self.config),
            "env_options": self.env_options,
        }


def evenly_spread_yaws(episodes: int, low: float = 0.0, high: float = 180.0) -> np.ndarray:
    """``episodes`` yaws (degrees) spread evenly over [low, high], both ends included."""
    if episodes == 1:
        return np.array([(low + high) / 2])
    return np.linspace(low, high, episodes)


def protocol_yaws(
    asset: ObjectAsset, episodes: int, override: tuple[float, float] | None = None
) -> np.ndarray:
    """The start yaws (degrees) of the protocol's ``episodes`` episodes on ``asset``: spread
    evenly over its reset range (:func:`graff.sim.config.reset_yaw_range`)."""
    return evenly_spread_yaws(episodes, *reset_yaw_range(asset, override))


# ------------------------------------------------------------------- episodes
def run_episode(
    env: gym.Env, policy: Policy, seed: int, yaw: float, config: EvalConfig
) -> metrics.EpisodeOutcome:
    """Run one episode, then the stability test on a successful grasp."""
    episode = rollout(env, policy, seed=seed, yaw=yaw)
    log, info = episode.log, episode.log.info
    success = log.success(config.hold_steps)
    contact_share = grasp_contact_share(cast("GraspEnv", env.unwrapped))
    stable = False
    if success and config.stability:
        if config.stability_protocol == "policy":
            assert episode.obs is not None  # the rollout reset the env
            stable = stability_test_with_policy(
                env, policy, episode.obs, config.force, config.perturb_steps
            )
        else:
            stable = stability_test(env, config.force, config.perturb_steps)
    return metrics.EpisodeOutcome(
        object=info["object"],
        yaw=float(yaw),
        seed=seed,
        success=success,
        stable=bool(stable),
        functional=metrics.grasp_functional(
            success, info["affordance_distance"], config.functional_threshold
        ),
        held_steps=task.held_streak(log.held),
        total_held_steps=sum(log.held),
        affordance_distance=float(info["affordance_distance"]),
        return_=log.return_,
        unstable=log.unstable,
        affordance_contact_share=contact_share,
        failure=failure_reason(log, config.hold_steps),
        plan=getattr(policy, "plan_status", None),
        affordance_point_error=float(info.get("affordance_point_error", float("nan"))),
        affordance_region_miss=float(info.get("affordance_region_miss", float("nan"))),
    )


# -------------------------------------------------------------------- objects
def evaluate(
    make_policy: PolicyFactory,
    objects: Sequence[str | ObjectAsset],
    env_options: dict[str, Any] | None = None,
    config: EvalConfig | None = None,
    progress: bool = True,
    journal: EpisodeJournal | None = None,
    workers: int = 1,
) -> Evaluation:
    """Evaluate a policy on each object: per-object metrics, their mean and the episodes.

    Objects are names (as ``resolve_object`` takes them) or assets; all are resolved before
    the first episode, so a bad name is an error at once. With a ``journal``, episodes it
    holds are reused and each new episode is recorded in it as it ends, so an interrupted
    evaluation resumes where it stopped. With ``workers`` > 1 the episodes run in that many
    forked processes; an episode depends only on its object, seed and yaw, so the results
    are those of one process.
    """
    config = config or EvalConfig()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    env_options = {k: v for k, v in (env_options or {}).items() if k != "object"}
    # Resolve every object first: a misspelt fifth object fails now, not after four objects.
    root = env_options.get("contactdb_root")
    assets = [resolve_object(name, contactdb_root=root) for name in objects]
    plan = [
        (index, config.seed + k, float(yaw))
        for index, asset in enumerate(assets)
        for k, yaw in enumerate(
            protocol_yaws(asset, config.episodes, env_options.get("yaw_range_deg"))
        )
    ]
    done: dict[tuple[int, int], metrics.EpisodeOutcome] = {}
    for index, seed, _ in plan:
        outcome = journal.get(assets[index].name, seed) if journal is not None else None
        if outcome is not None:
            done[index, seed] = outcome
    todo = [episode for episode in plan if (episode[0], episode[1]) not in done]
    bar = tqdm(total=len(plan), desc="evaluate", disable=not progress, unit="ep")
    bar.update(len(done))
    episode_runner = _EpisodeRunner(make_policy, assets, env_options, config)
    try:
        for index, seed, outcome in _run_episodes(episode_runner, todo, workers):
            done[index, seed] = outcome
            if journal is not None:
                journal.add(outcome)
            bar.update()
    finally:
        episode_runner.close()
        bar.close()
    per_object: dict[str, metrics.GraspMetrics] = {}
    episodes: list[metrics.EpisodeOutcome] = []
    for index, group in itertools.groupby(plan, key=lambda episode: episode[0]):
        outcomes = [done[index, seed] for _, seed, _ in group]
        per_object[outcomes[0].object] = metrics.summarise(outcomes)
        episodes.extend(outcomes)
    mean = metrics.mean_metrics(list(per_object.values()))
    return Evaluation(per_object, mean, episodes, config, env_options)


class _EpisodeRunner:
    """Runs protocol episodes, keeping one env (and its policy) for the object last run."""

    def __init__(
        self,
        make_policy: PolicyFactory,
        assets: Sequence[ObjectAsset],
        env_options: dict[str, Any],
        config: EvalConfig,
    ) -> None:
        self.make_policy, self.assets = make_policy, assets
        self.env_options, self.config = env_options, config
        self._index: int | None = None
        self._env: gym.Env | None = None
        self._policy: Policy | None = None

    def __call__(self, episode: tuple[int, int, float]) -> tuple[int, int, metrics.EpisodeOutcome]:
        index, seed, yaw = episode
        if index != self._index or self._env is None:
            self.close()
            self._env = gym.make("graff/Grasp-v0", object=self.assets[index], **self.env_options)
            self._policy = self.make_policy(self._env)
            self._index = index
        assert self._policy is not None
        return index, seed, run_episode(self._env, self._policy, seed, yaw, self.config)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
        self._env, self._policy, self._index = None, None, None


_worker_runner: _EpisodeRunner | None = None
"""A forked evaluation worker's runner (inherited from the parent at fork)."""


def _worker_episode(episode: tuple[int, int, float]) -> tuple[int, int, metrics.EpisodeOutcome]:
    assert _worker_runner is not None
    return _worker_runner(episode)


def _run_episodes(
    runner: _EpisodeRunner, todo: list[tuple[int, int, float]], workers: int
) -> Iterator[tuple[int, int, metrics.EpisodeOutcome]]:
    """Each episode of ``todo`` as it finishes, in this process or in ``workers`` forked ones
    (fork: the policy factory, often a closure, is inherited rather than pickled)."""
    global _worker_runner
    if workers == 1 or len(todo) <= 1:
        yield from map(runner, todo)
        return
    import multiprocessing

    _worker_runner = runner
    try:
        context = multiprocessing.get_context("fork")
        with context.Pool(min(workers, len(todo))) as pool:
            yield from pool.imap_unordered(_worker_episode, todo)
    finally:
        _worker_runner = None


def mean_and_std_over_runs(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean and standard deviation over several runs (seeds) of each mean metric."""
    keys = [k for k in results[0]["mean"] if k != "episodes"]
    out = {}
    for key in keys:
        values = [r["mean"][key] for r in results if r["mean"][key] is not None]
        out[key] = (
            {"mean": float(np.mean(values)), "std": float(np.std(values))}
            if values
            else {"mean": None, "std": None}
        )
    return out


def mass_scale_grid(
    make_policy: PolicyFactory,
    objects: Sequence[str | ObjectAsset],
    mass_ratios: Sequence[float],
    scale_ratios: Sequence[float],
    env_options: dict[str, Any] | None = None,
    config: EvalConfig | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """The paper's robustness study: metrics over m/m0 x s/s0 (m0 = the object's mass)."""
    base = dict(env_options or {})
    # Resolved once, before the first cell: a bad name fails at once.
    assets = [resolve_object(name, contactdb_root=base.get("contactdb_root")) for name in objects]
    rows = []
    for mass_ratio, scale_ratio in itertools.product(mass_ratios, scale_ratios):
        per_object: dict[str, metrics.GraspMetrics] = {}
        for asset in assets:
            options = {**base, "mass": asset.mass * mass_ratio, "scale": asset.scale * scale_ratio}
            result = evaluate(make_policy, [asset], options, config, progress=progress)
            per_object.update(result.per_object)
        mean = metrics.mean_metrics(list(per_object.values())).as_dict()
        rows.append({"mass_ratio": mass_ratio, "scale_ratio": scale_ratio, **mean})
    return rows


def write_results(result: dict[str, Any], out: str | Path) -> None:
    """``results.json`` and ``episodes.csv`` in ``out``, written atomically."""
    out = Path(out)
    summary = {k: v for k, v in result.items() if k != "episodes"}
    summary.setdefault("command", command_line())
    write_json(out / "results.json", summary)
    rows = result.get("episodes", [])
    if rows:

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)

        atomic_write(out / "episodes.csv", write)
