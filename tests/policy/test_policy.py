"""Stage II learner: network shapes, checkpoints, kill-and-resume, loading, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO

import graff  # noqa: F401
from graff.policy.agent import PolicyMismatchError, TrainedPolicy
from graff.policy.config import TrainConfig, TrainConfigError, env_options
from graff.policy.network import GraffExtractor
from graff.policy.train import EpisodeStats, latest_checkpoint, resume, train

STATE = ("proprio", "distances")


def _space(obs, image_hw=(128, 128), distances=600, channels=5):
    streams = {}
    if "image" in obs:
        streams["image"] = spaces.Box(0, 255, (channels, *image_hw), dtype=np.uint8)
    if "proprio" in obs:
        streams["proprio"] = spaces.Box(-np.inf, np.inf, (60,), dtype=np.float32)
    if "distances" in obs:
        streams["distances"] = spaces.Box(-np.inf, np.inf, (distances,), dtype=np.float32)
    return spaces.Dict(streams)


@pytest.mark.parametrize(
    "obs, features",
    [
        (("image", "proprio", "distances"), 1024),
        (("image",), 512),
        (("proprio", "distances"), 512),
        (("proprio",), 512),
        (("image", "distances"), 1024),
    ],
)
def test_extractor_output_shapes(obs, features):
    space = _space(obs)
    extractor = GraffExtractor(space)
    batch = {k: torch.rand(3, *v.shape) for k, v in space.spaces.items()}
    assert extractor(batch).shape == (3, features)
    assert extractor.features_dim == features


def test_extractor_follows_the_paper_cnn():
    extractor = GraffExtractor(_space(("image",), channels=4))
    convs = [m for m in extractor.cnn.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [
        (32, (8, 8), (4, 4)),
        (64, (4, 4), (3, 3)),
        (32, (3, 3), (1, 1)),
    ]
    assert extractor.cnn[-2].out_features == 512


def test_variants_are_env_configurations():
    full = env_options(TrainConfig(prior="graff", variant="full", objects=("mug",)))
    mapped = env_options(TrainConfig(prior="graff", variant="map", objects=("mug",)))
    contact = env_options(TrainConfig(prior="graff", variant="contact", objects=("mug",)))
    assert full["prior"] == "graff" and "reward" not in full
    assert mapped["prior"] == "graff" and mapped["reward"] == {"affordance": 0.0}
    assert contact["prior"] == "none"


def test_mass_curriculum_rises_to_the_full_mass():
    config = TrainConfig(mass_curriculum=(0.2, 1000))
    assert [config.mass_scale_at(s) for s in (0, 500, 1000, 5000)] == pytest.approx(
        [0.2, 0.6, 1.0, 1.0]
    )
    assert TrainConfig().mass_scale_at(0) == 1.0
    with pytest.raises(TrainConfigError, match="0 < start <= 1"):
        TrainConfig(mass_curriculum=(1.5, 1000))


def test_yaw_curriculum_widens_its_band_to_the_whole_range():
    config = TrainConfig(yaw_curriculum=(0.2, 0.6, 1000))
    bands = [config.yaw_band_at(s) for s in (0, 500, 1000, 5000)]
    assert bands == [
        pytest.approx(band) for band in [(0.2, 0.6), (0.1, 0.8), (0.0, 1.0), (0.0, 1.0)]
    ]
    assert TrainConfig().yaw_band_at(0) == (0.0, 1.0)
    with pytest.raises(TrainConfigError, match="0 <= low < high <= 1"):
        TrainConfig(yaw_curriculum=(0.5, 0.5, 1000))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(prior="magic"), "unknown prior 'magic'"),
        (dict(variant="half"), "unknown variant 'half'"),
        (dict(prior="com", variant="map"), "variant 'map' is an ablation of prior 'graff'"),
    ],
)
def test_bad_training_options(kwargs, message):
    with pytest.raises(TrainConfigError, match=message):
        TrainConfig(**kwargs)
    with pytest.raises(TrainConfigError, match="unknown preset"):
        TrainConfig.from_preset("huge")


def _smoke(**overrides) -> TrainConfig:
    base = dict(
        objects=("mug",),
        obs=STATE,
        ppo_n_envs=1,
        ppo_n_steps=64,
        ppo_total_steps=192,
        ppo_checkpoint_every=64,
    )
    return TrainConfig.from_preset("smoke", **{**base, **overrides})


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("run")
    train(_smoke(), run, progress=False)
    return run


@pytest.mark.parametrize("workers", [1, 2])
def test_a_bad_object_fails_before_the_run_folder_exists(tmp_path, workers):
    config = _smoke(objects=("mug", "mgu"), ppo_n_envs=2, ppo_n_workers=workers)
    with pytest.raises(ValueError, match="unknown object 'mgu'"):
        train(config, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()  # so the corrected command can use the same --out


def test_training_writes_checkpoints_config_and_logs(smoke_run):
    config = json.loads((smoke_run / "config.json").read_text())
    assert config["seed"] == 0 and config["train"]["prior"] == "graff"
    assert "torch" in config["versions"] and "mujoco" in config["versions"]
    model, state = latest_checkpoint(smoke_run)
    assert model.name == "step_000000000192.zip" and state.is_file()
    assert (smoke_run / "model.zip").is_file() and (smoke_run / "normalizer.pkl").is_file()
    assert any((smoke_run / "tb").rglob("events.out.tfevents.*"))
    assert (smoke_run / "episodes.csv").read_text().startswith("timesteps,env,object,yaw,success")


def test_episode_stats_record_the_start_yaw_and_the_held_streak():
    env = EpisodeStats(gym.make("graff/Grasp-v0", object="mug", obs=STATE, max_episode_steps=3))
    env.reset(seed=0, options={"yaw": 200.0})
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    infos = [env.step(zero)[4] for _ in range(3)]
    stats = infos[-1]["episode_stats"]
    assert "episode_stats" not in infos[0]
    assert stats["yaw"] == 200.0 and stats["object"] == "mug" and stats["length"] == 3
    assert stats["held_steps"] == 0 and stats["success"] is False
    env.reset(seed=1)
    low, high = env.unwrapped.yaw_range
    assert low <= env._log.yaw <= high and env._log.yaw != 200.0


def test_saved_policy_loads_and_acts_in_a_fresh_process(smoke_run):
    code = (
        "import gymnasium as gym, numpy as np, graff\n"
        "from graff.policy.agent import TrainedPolicy\n"
        f"policy = TrainedPolicy({str(smoke_run)!r})\n"
        "env = gym.make('graff/Grasp-v0', **policy.env_options)\n"
        "policy.check_compatible(env.observation_space)\n"
        "obs, _ = env.reset(seed=0)\n"
        "a1 = policy.act(obs); a2 = policy.act(obs)\n"
        "assert a1.shape == (30,) and np.array_equal(a1, a2)\n"
        "env.step(a1); print('acted')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "acted" in out.stdout


def test_policy_for_another_observation_space_is_rejected(smoke_run):
    policy = TrainedPolicy(smoke_run)
    env = gym.make("graff/Grasp-v0", object="mug", obs=("proprio", "distances"), prior="com")
    with pytest.raises(PolicyMismatchError, match="expects observations"):
        policy.check_compatible(env.observation_space)


def test_a_run_started_from_a_policy_carries_on_from_its_weights_and_statistics(
    smoke_run, tmp_path
):
    still = _smoke(ppo_learning_rate=1e-12)  # Adam moves no weight by more than ~1e-12 a step
    train(still, tmp_path / "init", progress=False, init=smoke_run)
    train(still, tmp_path / "fresh", progress=False)
    start = _parameters(smoke_run / "model.zip")
    for run, same in (("init", True), ("fresh", False)):
        weights = _parameters(tmp_path / run / "model.zip")
        close = all(torch.allclose(weights[k], start[k], atol=1e-6) for k in start)
        assert close is same, run
    before, after, fresh = (
        TrainedPolicy(run).obs_rms for run in (smoke_run, tmp_path / "init", tmp_path / "fresh")
    )
    for key in STATE:  # the statistics go on accumulating from the policy's own
        assert after[key].count == pytest.approx(before[key].count + fresh[key].count)
    config = json.loads((tmp_path / "init" / "config.json").read_text())
    assert config["init"] == str(smoke_run)


def test_a_run_cannot_start_from_a_policy_with_other_observations(smoke_run, tmp_path):
    config = _smoke(obs=("proprio",))
    with pytest.raises(PolicyMismatchError, match="expects observations"):
        train(config, tmp_path / "run", progress=False, init=smoke_run)
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_kill_and_resume_reaches_the_total_and_continues(tmp_path):
    run = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "graff.cli",
        "train",
        "--preset",
        "smoke",
        "--objects",
        "mug",
        "--obs",
        "proprio",
        "distances",
        "--n-envs",
        "3",
        "--n-workers",  # envs shared by worker processes, killed with the learner
        "2",
        "--steps",
        "100000",
        "--out",
        str(run),
        "--no-progress",
    ]
    proc = subprocess.Popen(
        cmd,
        env={**os.environ, "MUJOCO_GL": "egl"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    pointer = run / "checkpoints" / "latest.json"
    deadline = time.time() + 240
    while not pointer.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert pointer.exists(), proc.stderr.read().decode()[-2000:]
    killed_at = json.loads(pointer.read_text())["step"]
    assert 0 < killed_at < 100000
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "graff.cli",
            "train",
            "--resume",
            str(run),
            "--steps",
            str(killed_at + 256),
            "--no-progress",
        ],
        env={**os.environ, "MUJOCO_GL": "egl"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    final = json.loads(pointer.read_text())["step"]
    assert final >= killed_at + 256
    from stable_baselines3 import PPO

    assert PPO.load(run / "model.zip").num_timesteps == final


def test_reward_normaliser_statistics_are_checkpointed(smoke_run):
    import pickle

    _, state = latest_checkpoint(smoke_run)
    saved = pickle.loads(state.read_bytes())
    assert saved["ret_rms"].count > 1  # rewards were normalised and their statistics kept
    assert saved["returns"].shape == (_smoke().ppo.n_envs,)  # each env's running return


def test_training_clock_records_steps_and_seconds(smoke_run):
    clock = json.loads((smoke_run / "training.json").read_text())
    assert clock["steps"] == 192 and clock["seconds"] > 0  # 256 asked: whole updates of 3 x 64
    assert clock["sessions"][0]["start_step"] == 0
    assert list(clock["checkpoints"]) == ["64", "128", "192"]
    assert clock["checkpoints"]["192"] == clock["seconds"]


def test_exported_policy_evaluates_like_its_run(smoke_run, tmp_path, capsys):
    from graff.cli import main

    out = tmp_path / "shipped"
    assert main(["export", str(smoke_run), "--out", str(out)]) == 0
    shipped = json.loads((out / "policy.json").read_text())
    assert shipped["steps"] == 192 and shipped["seed"] == 0
    args = ["--episodes", "1", "--no-stability", "--json", "--no-progress"]
    capsys.readouterr()
    assert main(["evaluate", str(smoke_run), *args]) == 0
    from_run = json.loads(capsys.readouterr().out)
    assert main(["evaluate", str(out), *args]) == 0
    from_export = json.loads(capsys.readouterr().out)
    assert from_run["per_object"] == from_export["per_object"]
    # It carries the objects it was trained on, and meets those rather than the library's.
    assert (out / "objects" / "mug" / "object.json").is_file()
    assert TrainedPolicy(out).env_options["object"] == [str(out / "objects" / "mug")]
    assert TrainedPolicy(smoke_run).env_options["object"] == ["mug"]  # a run uses the library's


def test_a_trained_policy_evaluated_in_two_processes_gives_the_results_of_one(smoke_run, capsys):
    from graff.cli import main

    args = ["evaluate", str(smoke_run), "--episodes", "2", "--json", "--no-progress"]
    capsys.readouterr()
    assert main([*args, "--workers", "1"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert main([*args, "--workers", "2"]) == 0
    assert json.loads(capsys.readouterr().out) == one


def _parameters(model_path: Path) -> dict[str, torch.Tensor]:
    return PPO.load(model_path, device="cpu").policy.state_dict()


def test_interrupted_and_resumed_run_continues_identically(tmp_path, make_start_bank):
    # Rollouts of 50 steps per env end where the (shortened) 50-step episodes do, so the
    # checkpoint after the first update holds every env at an episode start: resuming
    # replays those resets instead of re-seeding the envs. The mass, yaw and start-state
    # curricula change the object's mass, start yaws and share of banked starts at every
    # update, so the resumed run must pick up all three (the bank from the run's own copy).
    bank = make_start_bank(tmp_path / "bank.npz", object="mug", obs=STATE)
    config = TrainConfig.from_preset(
        "smoke", objects=("mug",), env={"max_episode_steps": 50}, ppo_n_envs=2,
        ppo_n_workers=1, ppo_n_steps=50, ppo_total_steps=200, ppo_checkpoint_every=100,
        mass_curriculum=(0.4, 200), yaw_curriculum=(0.3, 0.5, 200),
        start_states=str(bank), start_share=0.8, start_share_until=300,
    )  # fmt: skip
    whole = train(config, tmp_path / "whole", progress=False)
    saved = json.loads((tmp_path / "whole" / "config.json").read_text())["train"]
    assert saved["start_states"] == "start_states.npz"
    assert (tmp_path / "whole" / "start_states.npz").is_file()
    part = train(config.with_ppo(total_steps=100), tmp_path / "part", progress=False)
    assert PPO.load(part, device="cpu").num_timesteps == 100
    episodes = tmp_path / "part" / "episodes.csv"
    with episodes.open("a") as f:  # as if killed after logging an episode past the checkpoint
        f.write(episodes.read_text().splitlines()[-1].replace("100,", "150,", 1) + "\n")
    bank.unlink()  # the resume reads the run's copy
    resumed = resume(tmp_path / "part", progress=False, total_steps=200)
    steps = [line.split(",")[0] for line in episodes.read_text().splitlines()[1:]]
    assert steps == [
        line.split(",")[0]
        for line in (tmp_path / "whole" / "episodes.csv").read_text().splitlines()[1:]
    ]
    expected, got = _parameters(whole), _parameters(resumed)
    assert expected.keys() == got.keys()
    for name in expected:
        torch.testing.assert_close(got[name], expected[name], rtol=0, atol=0, msg=name)


def test_init_and_resume_together_is_a_one_line_error(smoke_run, capsys):
    from graff.cli import main

    assert main(["train", "--resume", str(smoke_run), "--init", str(smoke_run)]) == 2
    assert "--init starts a new run; --resume continues one" in capsys.readouterr().err


def test_start_state_options_fail_with_one_line(tmp_path, make_start_bank):
    with pytest.raises(TrainConfigError, match=r"start_share must be in \[0, 1\]"):
        _smoke(start_states="bank.npz", start_share=1.2)
    with pytest.raises(TrainConfigError, match="start_share needs start_states"):
        _smoke(start_share=0.3)
    bank = make_start_bank(tmp_path / "bank.npz", object="mug", obs=STATE)
    with pytest.raises(ValueError, match="has no states of hammer"):
        train(_smoke(objects=("hammer",), start_states=str(bank), start_share=0.3),
              tmp_path / "run", progress=False)  # fmt: skip
    assert not (tmp_path / "run").exists()
    assert _smoke(start_states="b", start_share=0.4, start_share_until=100).start_share_at(50) == (
        pytest.approx(0.2)
    )


@pytest.mark.slow
def test_envs_inline_or_on_threads_train_the_weights_of_envs_in_processes(tmp_path):
    weights = {}
    for parallel in ("processes", "inline", "threads"):
        config = _smoke(ppo_n_envs=2, ppo_n_workers=2, ppo_parallel=parallel)
        weights[parallel] = _parameters(train(config, tmp_path / parallel, progress=False))
    for name, expected in weights["processes"].items():
        for parallel in ("inline", "threads"):
            got = weights[parallel][name]
            torch.testing.assert_close(got, expected, rtol=0, atol=0, msg=f"{parallel} {name}")


def test_the_update_gets_its_own_threads_and_the_rollout_gets_its_back(tmp_path, monkeypatch):
    from stable_baselines3.ppo import PPO as SB3PPO

    seen = []
    update = SB3PPO.train

    def record(self):
        seen.append(torch.get_num_threads())
        update(self)

    monkeypatch.setattr(SB3PPO, "train", record)
    config = _smoke(ppo_torch_threads=1, ppo_update_threads=2)
    train(config, tmp_path / "run", progress=False)
    assert seen == [2, 2, 2]  # three updates of 64 steps
    assert torch.get_num_threads() == 1


def test_a_run_packed_for_resume_holds_only_what_a_resume_needs(smoke_run, tmp_path):
    from graff.cli import main
    from graff.policy.train import pack_for_resume

    out = tmp_path / "packed"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "step_000000000064.zip").write_bytes(b"an older pack's checkpoint")
    assert main(["export", str(smoke_run), "--out", str(out), "--for-resume"]) == 0
    model, state = latest_checkpoint(out)
    assert model.read_bytes() == latest_checkpoint(smoke_run)[0].read_bytes()
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == sorted(
        ["latest.json", model.name, state.name]
    )  # the older checkpoint is gone, so a committed pack does not grow
    for name in ("config.json", "training.json", "episodes.csv"):
        assert (out / name).read_bytes() == (smoke_run / name).read_bytes()
    assert not (out / "tb").exists() and not (out / "model.zip").exists()
    with pytest.raises(ValueError, match="a folder other than the run's"):
        pack_for_resume(smoke_run, smoke_run)
    with pytest.raises(FileNotFoundError, match="is this a graff run directory"):
        pack_for_resume(tmp_path / "nothing", tmp_path / "elsewhere")


def test_a_packed_run_resumes_where_it_stopped(smoke_run, tmp_path):
    from graff.policy.train import pack_for_resume

    packed = pack_for_resume(smoke_run, tmp_path / "packed")
    step = json.loads((packed / "checkpoints" / "latest.json").read_text())["step"]
    resumed = resume(packed, progress=False, total_steps=step + 64)
    assert PPO.load(resumed, device="cpu").num_timesteps > step


def test_a_linear_learning_rate_falls_to_zero_by_the_last_step(tmp_path):
    from graff.policy.train import learning_rate

    config = _smoke(ppo_lr_schedule="linear", ppo_learning_rate=1e-3)
    schedule = learning_rate(config.ppo)
    assert callable(schedule) and schedule(1.0) == 1e-3 and schedule(0.25) == pytest.approx(2.5e-4)
    # SB3 sets the rate before each update from the progress left: the last one is at 0.
    model = PPO.load(train(config, tmp_path / "run", progress=False), device="cpu")
    assert model.policy.optimizer.param_groups[0]["lr"] == 0.0
    constant = PPO.load(train(_smoke(), tmp_path / "constant", progress=False), device="cpu")
    assert constant.policy.optimizer.param_groups[0]["lr"] == _smoke().ppo.learning_rate
    with pytest.raises(TrainConfigError, match="unknown lr_schedule 'cosine'"):
        _smoke(ppo_lr_schedule="cosine")


def test_by_failure_sampling_weights_objects_by_their_recent_failures():
    from graff.policy.config import FAILURE_WINDOW, object_weights

    objects = ["easy", "hard", "new"]
    weights = object_weights({"easy": [True] * 4, "hard": [False, True]}, objects)
    # failure rates 0, 0.5 and 1 (no episode yet): half uniform, half by failure
    assert weights == pytest.approx({"easy": 1 / 6, "hard": 1 / 6 + 1 / 6, "new": 1 / 6 + 1 / 3})
    assert sum(weights.values()) == pytest.approx(1.0)
    assert object_weights({n: [True] for n in objects}, objects) == {n: 1 / 3 for n in objects}
    old_failures = [False] * 50 + [True] * FAILURE_WINDOW  # only the last window counts
    assert object_weights({"easy": old_failures, "hard": [False]}, ["easy", "hard"]) == {
        "easy": 0.25, "hard": 0.75,
    }  # fmt: skip
    with pytest.raises(TrainConfigError, match="unknown object_sampling 'hardest'"):
        _smoke(object_sampling="hardest")


def test_a_resumed_run_with_failure_sampling_continues_identically(tmp_path):
    # As the test above: 50-step rollouts end where the 50-step episodes do, and the
    # resumed run must rebuild each object's outcomes from its episode log.
    config = TrainConfig.from_preset(
        "smoke", objects=("mug", "apple"), obs=STATE, env={"max_episode_steps": 50},
        ppo_n_envs=2, ppo_n_workers=1, ppo_n_steps=50, ppo_total_steps=300,
        ppo_checkpoint_every=100, object_sampling="by_failure",
    )  # fmt: skip
    whole = train(config, tmp_path / "whole", progress=False)
    resumed = resume(
        train(config.with_ppo(total_steps=200), tmp_path / "part", progress=False).parent,
        progress=False,
        total_steps=300,
    )
    logged = [
        [line.split(",")[2] for line in (tmp_path / run / "episodes.csv").read_text().splitlines()]
        for run in ("whole", "part")
    ]
    assert logged[0] == logged[1] and {"mug", "apple"} <= set(logged[0])
    expected, got = _parameters(whole), _parameters(resumed)
    for name in expected:
        torch.testing.assert_close(got[name], expected[name], rtol=0, atol=0, msg=name)
