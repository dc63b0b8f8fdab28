"""``graff bench``: graff's speed against anchors measured in the same run, as ratios.

Two benchmarks, each with its anchors:

* ``env``: ``graff/Grasp-v0`` steps/s with state and with image observations against raw
  ``mj_step`` x frame skip on the env's own model, and gymnasium-robotics'
  ``AdroitHandRelocate-v1`` against its own raw physics (the same kind of overhead, for
  reference). Targets: state env / raw physics >= 0.87 (at most 15 % overhead); image cost
  per step at most one RGB-D render pass + 1 ms.
* ``training``: env steps/s during PPO (graff's training path: same vectorised envs,
  normaliser, network and torch threads) against the same PPO on the baseline path (envs in
  worker processes, a one-thread update) and against the vectorised envs alone, alternating
  one update's worth of steps at a time. Targets: at least 2x the baseline path; learning
  overhead ``1 - training / env`` at most 40 %.

Absolute rates depend on the machine and on whatever else runs on it; the ratios are what
to compare. ``benchmarks/`` holds thin scripts calling this module.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import mujoco
import numpy as np

from graff.sim.config import STATE_OBS

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

BENCHMARKS = ("env", "training")


# ---------------------------------------------------------------------- env
EPISODE = 200
"""Steps between resets, for the env and its raw-physics anchor alike."""


class _Stepper:
    """Steps one thing (an env, or bare physics standing in for it) in timed chunks."""

    def __init__(self, step, reset) -> None:
        self.step, self.reset, self.count, self.seconds = step, reset, 0, 0.0
        self.reset()

    def run(self, n: int) -> None:
        start = time.perf_counter()
        for _ in range(n):
            self.step(self.count % 256)
            self.count += 1
            if self.count % EPISODE == 0:
                self.reset()
        self.seconds += time.perf_counter() - start

    @property
    def rate(self) -> float:
        return self.count / self.seconds


def _env_stepper(env: gym.Env, actions: np.ndarray, seed: int = 0) -> _Stepper:
    """``env.step`` with a fixed sequence of random actions, reset every episode."""
    return _Stepper(lambda i: env.step(actions[i]), lambda: env.reset(seed=seed))


def _physics_stepper(env: gym.Env, actions: np.ndarray, seed: int = 0) -> _Stepper:
    """Bare ``mj_step`` x frame skip on the env's model, from the env's reset state, with the
    controls the same actions command (absolute targets, or targets moved by each delta)."""
    base: Any = env.unwrapped  # graff's GraspEnv or Adroit's MujocoEnv
    model, frame_skip = base.model, base.frame_skip
    low, high = model.actuator_ctrlrange.T
    env.reset(seed=seed)
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    start_state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, base.data, start_state, spec)
    start_ctrl = base.data.ctrl.copy()
    from graff.sim.actions import delta_targets

    config: Any = getattr(base, "config", None)  # graff's env; Adroit's own has absolute targets
    delta = config is not None and config.action_mode == "delta"
    span = (config.action_delta if delta else 1.0) * (high - low)

    def step(i: int) -> None:
        if delta:
            data.ctrl[:] = delta_targets(data.ctrl, actions[i], span, low, high)
        else:
            data.ctrl[:] = low + (actions[i] + 1.0) * 0.5 * (high - low)
        mujoco.mj_step(model, data, nstep=frame_skip)

    def reset() -> None:
        mujoco.mj_setState(model, data, start_state, spec)
        data.ctrl[:] = start_ctrl
        mujoco.mj_forward(model, data)

    return _Stepper(step, reset)


def interleaved_rates(steppers: dict[str, _Stepper], steps: int, chunk: int = 100) -> dict:
    """Steps/s of each stepper, measured in alternating chunks so that a machine's load
    changes hit them all alike (ratios stay meaningful on a busy machine)."""
    for stepper in steppers.values():  # warm-up
        stepper.run(20)
        stepper.count, stepper.seconds = 0, 0.0
    for _ in range(max(1, steps // chunk)):
        for stepper in steppers.values():
            stepper.run(chunk)
    return {name: stepper.rate for name, stepper in steppers.items()}


def _render_stepper(env: gym.Env) -> _Stepper:
    """One egocentric RGB-D render pass of ``env``'s current scene per step."""
    return _Stepper(lambda i: cast("GraspEnv", env.unwrapped).render_egocentric(), lambda: None)


def support_contacts(env: gym.Env, settle_steps: int = 20) -> int:
    """Contacts between the object and the table once the object has settled at rest."""
    base = cast("GraspEnv", env.unwrapped)
    env.reset(seed=0)
    for _ in range(settle_steps):
        info = env.step(base.hold_action())[-1]
    return int(info["object_table_contacts"])


def env_benchmark(steps: int = 3000, object_name: str = "mug") -> dict[str, Any]:
    """The env against raw physics and against AdroitHandRelocate-v1 (see module docstring)."""
    import graff  # noqa: F401  (registers graff/Grasp-v0)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import gymnasium_robotics  # noqa: F401  (registers the Adroit envs)

        adroit = gym.make("AdroitHandRelocate-v1")
    state_env = gym.make("graff/Grasp-v0", object=object_name, obs=STATE_OBS)
    paper_env = gym.make("graff/Grasp-v0", object=object_name, obs=STATE_OBS, physics="paper")
    image_env = gym.make("graff/Grasp-v0", object=object_name, obs=("image", *STATE_OBS))
    rng = np.random.default_rng(0)
    n_actions = cast(gym.spaces.Box, state_env.action_space).shape[0]
    n_adroit_actions = cast(gym.spaces.Box, adroit.action_space).shape[0]
    actions = rng.uniform(-1, 1, (256, n_actions)).astype(np.float32)
    adroit_actions = rng.uniform(-1, 1, (256, n_adroit_actions)).astype(np.float32)
    contacts = {"fast": support_contacts(state_env), "paper": support_contacts(paper_env)}
    rates = interleaved_rates(
        {
            "raw": _physics_stepper(state_env, actions),
            "raw_paper": _physics_stepper(paper_env, actions),
            "state": _env_stepper(state_env, actions),
            "adroit_raw": _physics_stepper(adroit, adroit_actions),
            "adroit": _env_stepper(adroit, adroit_actions),
        },
        steps,
    )
    image = interleaved_rates(
        {
            "state": _env_stepper(state_env, actions),
            "image": _env_stepper(image_env, actions),
            "render": _render_stepper(image_env),
        },
        max(50, steps // 5),
        chunk=50,
    )
    render_ms = 1000 / image["render"]
    for env in (state_env, paper_env, image_env, adroit):
        env.close()
    raw, state = rates["raw"], rates["state"]
    grasp_env = cast("GraspEnv", state_env.unwrapped)
    return {
        "object": object_name,
        "frame_skip": grasp_env.frame_skip,
        "physics": grasp_env.config.physics,
        "action_mode": grasp_env.config.action_mode,
        "raw_physics_steps_per_s": raw,
        "raw_physics_paper_steps_per_s": rates["raw_paper"],
        "ratio_raw_vs_paper_physics": raw / rates["raw_paper"],
        "support_contacts": contacts[grasp_env.config.physics],
        "support_contacts_paper": contacts["paper"],
        "env_state_steps_per_s": state,
        "env_image_steps_per_s": image["image"],
        "rgbd_render_pass_ms": render_ms,
        "adroit_relocate_raw_steps_per_s": rates["adroit_raw"],
        "adroit_relocate_env_steps_per_s": rates["adroit"],
        "ratio_state_vs_raw": state / raw,
        "ratio_adroit_env_vs_its_raw": rates["adroit"] / rates["adroit_raw"],
        "ratio_state_vs_adroit_env": state / rates["adroit"],
        "image_overhead_ms_beyond_render": 1000 / image["image"]
        - 1000 / image["state"]
        - render_ms,
    }


def format_env(r: dict[str, Any]) -> str:
    return "\n".join(
        [
            f"(a) raw mj_step x{r['frame_skip']} on the env's model : "
            f"{r['raw_physics_steps_per_s']:9.0f} steps/s  (physics={r['physics']!r})",
            f"    the same with physics='paper'            : "
            f"{r['raw_physics_paper_steps_per_s']:9.0f} steps/s  "
            f"(ratio {r['ratio_raw_vs_paper_physics']:.2f}, target >= 3)",
            f"    object-table contacts at rest            : {r['support_contacts']:9d}  "
            f"(physics='paper': {r['support_contacts_paper']})",
            f"(b) graff/Grasp-v0, state observations       : "
            f"{r['env_state_steps_per_s']:9.0f} steps/s",
            f"(c) graff/Grasp-v0, image observations       : "
            f"{r['env_image_steps_per_s']:9.0f} steps/s",
            f"    one egocentric RGB-D render pass         : {r['rgbd_render_pass_ms']:9.2f} ms",
            f"(d) AdroitHandRelocate-v1                    : "
            f"{r['adroit_relocate_env_steps_per_s']:9.0f} steps/s",
            f"    its raw physics                          : "
            f"{r['adroit_relocate_raw_steps_per_s']:9.0f} steps/s",
            f"ratio (b)/(a)           : {r['ratio_state_vs_raw']:.2f}  (target >= 0.87; "
            f"Adroit's own (d)/raw: {r['ratio_adroit_env_vs_its_raw']:.2f})",
            f"ratio (b)/(d)           : {r['ratio_state_vs_adroit_env']:.2f}  (graff's env has "
            "a table, an object and 20 more contacts to resolve)",
            f"image cost beyond render: {r['image_overhead_ms_beyond_render']:.2f} ms/step "
            "(target <= 1 ms)",
        ]
    )


# ----------------------------------------------------------------- training
BASELINE_PATH = {"parallel": "processes", "update_threads": None}
"""The training path before threaded envs and a two-thread update (the anchor)."""


def training_benchmark(
    preset: str = "cpu",
    obs: tuple[str, ...] = STATE_OBS,
    object_name: str = "mug",
    updates: int = 4,
    variants: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Env steps/s inside PPO on the preset's path and on :data:`BASELINE_PATH`, against
    the preset's vectorised envs alone; ``variants`` (name: PPO overrides of the preset)
    are measured beside them.

    All alternate, one PPO update's worth of steps at a time, so that load on the
    machine hits all alike (each has its own envs; the idle ones' workers wait).
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from graff.policy.config import TrainConfig
    from graff.policy.train import UpdateThreads, make_vec_env, normalize_observations, ppo_kwargs

    config = TrainConfig.from_preset(preset, objects=(object_name,), obs=tuple(obs))
    baseline = config.with_ppo(**BASELINE_PATH)
    per_update = config.ppo.n_steps * config.ppo.n_envs
    alone = make_vec_env(config)
    alone.reset()
    rng = np.random.default_rng(0)
    n_actions = cast(gym.spaces.Box, alone.action_space).shape[0]
    actions = rng.uniform(-1, 1, (64, alone.num_envs, n_actions))
    actions = actions.astype(np.float32)
    torch.set_num_threads(config.ppo.torch_threads)
    models, threads = {}, {}
    paths = {"training": config, "baseline": baseline}
    paths.update({name: config.with_ppo(**ppo) for name, ppo in (variants or {}).items()})
    for name, variant in paths.items():
        models[name] = PPO(
            "MultiInputPolicy",
            normalize_observations(make_vec_env(variant), variant),
            **ppo_kwargs(variant, run=None),
        )
        models[name].set_logger(Logger(folder=None, output_formats=[]))  # no SB3-* in /tmp
        threads[name] = UpdateThreads(variant.ppo.torch_threads, variant.ppo.learner_update_threads)
    elapsed = {"env": 0.0, **dict.fromkeys(models, 0.0)}
    try:
        for name, model in models.items():  # warm-up update
            model.learn(per_update, callback=threads[name])
        for i in range(20):
            alone.step(actions[i % 64])
        for _ in range(updates):
            start = time.perf_counter()
            for i in range(config.ppo.n_steps):
                alone.step(actions[i % 64])
            elapsed["env"] += time.perf_counter() - start
            for name, model in models.items():
                start = time.perf_counter()
                model.learn(per_update, callback=threads[name], reset_num_timesteps=False)
                elapsed[name] += time.perf_counter() - start
    finally:
        alone.close()
        for model in models.values():
            train_env = model.get_env()
            assert train_env is not None  # PPO was built with its env
            train_env.close()
    rates = {name: updates * per_update / seconds for name, seconds in elapsed.items()}
    return {
        "preset": preset,
        "obs": list(obs),
        "object": object_name,
        "envs": config.ppo.n_envs,
        "workers": config.ppo.workers,
        "parallel": config.ppo.parallel,
        "torch_threads": config.ppo.torch_threads,
        "update_threads": config.ppo.learner_update_threads,
        "baseline": {
            "parallel": baseline.ppo.parallel,
            "update_threads": baseline.ppo.learner_update_threads,
        },
        "updates": updates,
        "env_steps_per_s": rates["env"],
        "training_steps_per_s": rates["training"],
        "baseline_training_steps_per_s": rates["baseline"],
        "speedup_vs_baseline": rates["training"] / rates["baseline"],
        "learning_overhead": 1 - rates["training"] / rates["env"],
        "variants": {
            name: {
                "ppo": ppo,
                "training_steps_per_s": rates[name],
                "speedup_vs_baseline": rates[name] / rates["baseline"],
            }
            for name, ppo in (variants or {}).items()
        },
    }


def format_training(r: dict[str, Any]) -> str:
    base = r["baseline"]
    return "\n".join(
        [
            f"envs: {r['envs']} on {r['workers']} {r['parallel']}, update on "
            f"{r['update_threads']} threads, obs: {' '.join(r['obs'])}, preset: {r['preset']}",
            f"vectorised env alone : {r['env_steps_per_s']:8.0f} steps/s",
            f"PPO training         : {r['training_steps_per_s']:8.0f} steps/s",
            f"baseline path        : {r['baseline_training_steps_per_s']:8.0f} steps/s  "
            f"({base['parallel']}, update on {base['update_threads']} thread(s))",
            f"speed-up vs baseline : {r['speedup_vs_baseline']:8.2f} x  (target >= 2)",
            f"learning overhead    : {100 * r['learning_overhead']:5.1f} %  (target <= 40 %)",
            *(
                f"{name:<21}: {v['training_steps_per_s']:8.0f} steps/s  "
                f"{v['speedup_vs_baseline']:5.2f} x vs baseline"
                for name, v in r.get("variants", {}).items()
            ),
        ]
    )


# ---------------------------------------------------------------------- CLI
def run(
    which: tuple[str, ...] = BENCHMARKS,
    steps: int = 3000,
    object_name: str = "mug",
    preset: str = "cpu",
    inline_envs: tuple[int, ...] = (),
) -> dict[str, Any]:
    """Run the chosen benchmarks; returns their results and the package versions
    (``inline_envs``: also train with the learner stepping that many envs, each)."""
    from graff.io import versions

    unknown = set(which) - set(BENCHMARKS)
    if unknown:
        raise ValueError(
            f"unknown benchmark(s) {sorted(unknown)}; allowed: {', '.join(BENCHMARKS)}"
        )
    results: dict[str, Any] = {"versions": versions()}
    if "training" in which:
        variants = {
            f"inline_envs={n}": {"parallel": "inline", "inline_envs": n} for n in inline_envs
        }
        results["training"] = training_benchmark(preset, STATE_OBS, object_name, variants=variants)
    if "env" in which:
        results["env"] = env_benchmark(steps, object_name)
    return results


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``graff bench`` to the ``graff`` parser."""
    parser = subparsers.add_parser(
        "bench",
        help="performance benchmarks: ratios against raw MuJoCo, Adroit and the env alone",
        description="Env: graff/Grasp-v0 against raw mj_step on its own model and against "
        "AdroitHandRelocate-v1 (target: state obs >= 0.87 of raw physics; images <= one "
        "render pass + 1 ms). Training: env steps/s inside PPO against the vectorised envs "
        "alone (target: overhead <= 40 %). Ratios come from one run on one machine.",
    )
    parser.add_argument("--only", nargs="+", choices=BENCHMARKS, default=list(BENCHMARKS))
    parser.add_argument("--steps", type=int, default=3000, help="env steps per rate (3000)")
    parser.add_argument("--object", default="mug")
    parser.add_argument("--preset", default="cpu", help="PPO preset of the training benchmark")
    parser.add_argument(
        "--inline-envs",
        nargs="+",
        type=int,
        default=[],
        metavar="N",
        help="training: also measure the inline path with the learner stepping N envs",
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", type=Path, metavar="FILE.json", help="also write them here")
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    from graff.io import command_line, write_json

    if args.steps < 100:
        raise ValueError(f"--steps must be >= 100, got {args.steps}")
    results = {
        "command": command_line(),
        **run(tuple(args.only), args.steps, args.object, args.preset, tuple(args.inline_envs)),
    }
    if args.out:
        write_json(args.out, results)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    if "env" in results:
        print(format_env(results["env"]))
    if "training" in results:
        print(format_training(results["training"]))
    return 0
