"""Demonstration files: lossless round trip, exact replay, clear errors on bad files."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest
from gymnasium import spaces

import graff
from graff.baselines.demos import (
    FORMAT,
    FORMAT_VERSION,
    DemoEpisode,
    DemoMismatchError,
    load_demos,
    write_demos,
)
from graff.cli import main

STATE = ("proprio", "distances")
OPTIONS = {"object": "cup", "obs": list(STATE), "prior": "graff"}


def _episode(rng: np.random.Generator, name: str = "cup", steps: int = 7) -> DemoEpisode:
    return DemoEpisode(
        object=name,
        yaw=float(rng.uniform(0, 180)),
        seed=int(rng.integers(2**31)),
        env_options={**OPTIONS, "object": name},
        observations={
            "proprio": rng.normal(size=(steps + 1, 60)).astype(np.float32),
            "distances": rng.normal(size=(steps + 1, 600)).astype(np.float32),
        },
        actions=rng.uniform(-1, 1, size=(steps, 30)).astype(np.float32),
        rewards=rng.normal(size=steps),
        held=rng.random(steps) > 0.5,
    )


def _assert_same(loaded: DemoEpisode, written: DemoEpisode) -> None:
    assert (loaded.object, loaded.yaw, loaded.seed) == (written.object, written.yaw, written.seed)
    assert loaded.env_options == written.env_options
    assert loaded.observations.keys() == written.observations.keys()
    for key, value in written.observations.items():
        assert loaded.observations[key].dtype == value.dtype
        np.testing.assert_array_equal(loaded.observations[key], value)
    for name in ("actions", "rewards", "held"):
        assert getattr(loaded, name).dtype == getattr(written, name).dtype
        np.testing.assert_array_equal(getattr(loaded, name), getattr(written, name))


def _env_spaces(obs: dict[str, int], actions: int = 30) -> tuple[spaces.Dict, spaces.Box]:
    streams = {k: spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32) for k, n in obs.items()}
    return spaces.Dict(streams), spaces.Box(-1, 1, (actions,), dtype=np.float32)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One real expert demonstration of the cup, recorded through the CLI."""
    out = tmp_path_factory.mktemp("demos") / "cup.h5"
    args = ["demos", "record", "--objects", "cup", "--per-object", "1", "--out", str(out)]
    assert main(args) == 0
    return out


def test_round_trip_is_lossless(tmp_path):
    rng = np.random.default_rng(0)
    written = [_episode(rng, "cup", 7), _episode(rng, "apple", 5), _episode(rng, "cup", 3)]
    expert = {"cup": {"attempts": 3, "successes": 2, "success_rate": 2 / 3}}
    assert write_demos(tmp_path / "d.h5", written, attrs={"expert": expert}) == 3
    demos = load_demos(tmp_path / "d.h5")
    assert len(demos.episodes) == 3
    for loaded, original in zip(demos.episodes, written, strict=True):
        _assert_same(loaded, original)
    assert demos.attrs["expert"] == expert
    assert demos.attrs["format"] == FORMAT
    assert demos.objects == ["cup", "apple"]
    assert demos.observation_shapes == {"proprio": (60,), "distances": (600,)}
    obs, actions = demos.for_objects(["cup"]).flatten()
    assert actions.shape == (10, 30) and obs["distances"].shape == (10, 600)
    np.testing.assert_array_equal(obs["proprio"][7:], written[2].observations["proprio"][:-1])


def _assert_replays_exactly(episode: DemoEpisode) -> None:
    env = gym.make(graff.ENV_ID, **episode.env_options)
    obs, _ = env.reset(seed=episode.seed, options={"yaw": episode.yaw})
    for t, action in enumerate(episode.replay_actions):
        for key, value in obs.items():
            np.testing.assert_array_equal(value, episode.observations[key][t])
        obs, reward, *_ = env.step(action)
        assert reward == episode.rewards[t]
    env.close()


def test_recorded_episode_is_a_success_and_replays_exactly(recorded):
    demos = load_demos(recorded)
    assert demos.attrs["expert"]["cup"]["successes"] == 1
    (episode,) = demos.episodes
    assert len(episode) == 200 and episode.held[-50:].all()
    assert 180.0 <= episode.yaw <= 360.0  # the cup's own start-yaw range, where evaluation is
    assert episode.executed_actions is None and demos.attrs["action_noise"] == 0
    assert demos.observation_shapes == {"proprio": (60,), "distances": (600,)}
    _assert_replays_exactly(episode)


def test_noisy_recording_labels_with_the_experts_actions(tmp_path, capsys):
    out = tmp_path / "noisy.h5"
    args = ["demos", "record", "--objects", "cup", "--per-object", "1", "--out", str(out)]
    assert main([*args, "--action-noise", "0.05"]) == 0
    demos = load_demos(out)
    (episode,) = demos.episodes
    assert demos.attrs["action_noise"] == 0.05 and episode.held[-50:].all()
    noise = episode.executed_actions - episode.actions
    assert 0.03 < noise.std() < 0.06  # clipping at the action bounds trims it a little
    _assert_replays_exactly(episode)  # the executed actions, not the labels, replay it
    assert main([*args, "--action-noise", "-1"]) == 2
    assert "action_noise must be in [0, 1], got -1.0" in capsys.readouterr().err


def test_writing_no_episodes_fails_and_leaves_no_file(tmp_path):
    with pytest.raises(ValueError, match="no episodes"):
        write_demos(tmp_path / "d.h5", [])
    assert not (tmp_path / "d.h5").exists()


def test_empty_files_give_clear_errors(tmp_path):
    (tmp_path / "zero.h5").touch()
    with pytest.raises(ValueError, match="empty demonstration file"):
        load_demos(tmp_path / "zero.h5")
    with h5py.File(tmp_path / "none.h5", "w") as f:
        f.attrs.update(format=FORMAT, format_version=FORMAT_VERSION)
        f.create_group("episodes")
    with pytest.raises(ValueError, match="empty demonstration file"):
        load_demos(tmp_path / "none.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(ValueError, match="not an HDF5"):
        load_demos(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.create_group("data")
    with pytest.raises(ValueError, match=f"not a {FORMAT} file"):
        load_demos(tmp_path / "other.h5")
    with pytest.raises(FileNotFoundError):
        load_demos(tmp_path / "missing.h5")


def test_corrupt_episode_lengths_are_refused(tmp_path):
    write_demos(tmp_path / "d.h5", [_episode(np.random.default_rng(1))])
    with h5py.File(tmp_path / "d.h5", "a") as f:
        del f["episodes/000000/rewards"]
        f["episodes/000000/rewards"] = np.zeros(3)
    with pytest.raises(ValueError, match="episode 0 is corrupt"):
        load_demos(tmp_path / "d.h5")


def test_mismatched_files_give_clear_errors(tmp_path):
    write_demos(tmp_path / "d.h5", [_episode(np.random.default_rng(2))])
    demos = load_demos(tmp_path / "d.h5")
    demos.check_compatible(*_env_spaces({"proprio": 60, "distances": 600}), prior="graff")
    cases = [
        (_env_spaces({"proprio": 60}), "graff", r"streams \['distances'\] are not in the env"),
        (_env_spaces({"proprio": 60, "distances": 300}), "graff", "'distances' has shape"),
        (_env_spaces({"proprio": 60, "distances": 600}, 24), "graff", "actions have size 30"),
        (_env_spaces({"proprio": 60, "distances": 600}), "none", "recorded with prior"),
    ]
    for env_spaces, prior, message in cases:
        with pytest.raises(DemoMismatchError, match=message):
            demos.check_compatible(*env_spaces, prior=prior)
    with pytest.raises(DemoMismatchError, match=r"no demonstrations of \['mug'\]"):
        demos.for_objects(["mug"])


def test_cli_reports_a_bad_file_without_a_traceback(tmp_path, capsys):
    (tmp_path / "zero.h5").touch()
    args = ["dapg", "train", "--demos", str(tmp_path / "zero.h5"), "--object", "cup"]
    assert main([*args, "--out", str(tmp_path / "run")]) == 2
    assert "empty demonstration file" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
