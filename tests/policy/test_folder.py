"""Policy folders hold no pickle: export round trip, legacy conversion, refused payloads."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import zipfile
from pathlib import Path
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv

from graff.cli import main
from graff.io import write_json
from graff.policy.agent import (
    TrainedPolicy,
    UnsafePolicyError,
    load_pickled_policy,
    normalize_observation,
)
from graff.policy.export import convert_legacy_policy, export_policy
from graff.policy.folder import NETWORK_JSON, NORMALIZER, WEIGHTS
from graff.policy.network import policy_kwargs

NORMALISED = ("proprio", "targets")


class ToyEnv(gym.Env):
    """Observations like the grasping env's (an image and state streams), no simulator.

    ``targets`` and the actions have bounds that differ per element, as a check that a
    folder writes every bound."""

    def __init__(self, image: bool) -> None:
        streams: dict[str, spaces.Space] = {
            "proprio": spaces.Box(-np.inf, np.inf, (7,), dtype=np.float32),
            "targets": spaces.Box(
                np.linspace(-1, 0, 4, dtype=np.float32), np.ones(4, dtype=np.float32)
            ),
        }
        if image:
            streams["image"] = spaces.Box(0, 255, (64, 64, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(streams)
        low, high = np.array([-1, -1, -0.5], np.float32), np.array([1, 0.5, 1], np.float32)
        self.action_space = spaces.Box(low, high)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        return self.observation_space.sample(), 0.0, False, False, {}


class Payload:
    """Unpickling this creates ``marker``: stands for any code a pickle can run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (exec, (f"open({str(self.marker)!r}, 'w').close()",))


def _make_run(
    folder: Path, network: str, image: bool, use_sde: bool = False
) -> tuple[PPO, dict[str, RunningMeanStd]]:
    """A training run directory as ``graff train`` leaves it, from an untrained model with
    made-up normaliser statistics."""
    kwargs = {**policy_kwargs(network, 64), "log_std_init": -0.5}
    venv = DummyVecEnv([lambda: ToyEnv(image)])
    model = PPO(
        "MultiInputPolicy",
        venv,
        policy_kwargs=kwargs,
        n_steps=8,
        batch_size=8,
        device="cpu",
        seed=0,
        use_sde=use_sde,
    )
    rng = np.random.default_rng(0)
    obs_rms = {}
    for key in NORMALISED:
        rms = RunningMeanStd(shape=venv.observation_space[key].shape)
        rms.mean, rms.var = rng.normal(size=rms.mean.shape), rng.random(rms.mean.shape)
        rms.count = 123.0001
        obs_rms[key] = rms
    folder.mkdir(parents=True)
    write_json(folder / "config.json", {"train": {}, "env_options": {}, "seed": 0})
    (folder / "checkpoints").mkdir()
    for path in (folder / "model.zip", folder / "checkpoints" / "step_000000000008.zip"):
        model.save(path)
    (folder / "normalizer.pkl").write_bytes(pickle.dumps({"obs_rms": obs_rms}))
    (folder / "checkpoints" / "step_000000000008.pkl").write_bytes(
        pickle.dumps({"obs_rms": obs_rms})
    )
    return model, obs_rms


def _observations(image: bool, n: int = 8) -> list[dict[str, np.ndarray]]:
    space = ToyEnv(image).observation_space
    space.seed(1)
    return [space.sample() for _ in range(n)]


@pytest.mark.parametrize(
    "network, image, sde",
    [("graff", True, False), ("mlp", False, False), ("mlp", False, True)],
    ids=["graff-image", "mlp-state", "mlp-gsde"],
)
def test_an_exported_folder_acts_exactly_as_the_model(tmp_path, network, image, sde, no_unpickling):
    model, obs_rms = _make_run(tmp_path / "run", network, image, use_sde=sde)
    out = export_policy(tmp_path / "run", tmp_path / "shipped")
    assert not [p.name for p in out.rglob("*") if p.suffix in (".zip", ".pkl")]
    description = json.loads((out / NETWORK_JSON).read_text())
    assert description["network"] == network and description["log_std_init"] == -0.5
    assert description["use_sde"] is sde
    assert description["normalizer"]["keys"] == list(NORMALISED)
    with no_unpickling():
        loaded = TrainedPolicy(out)
    run = TrainedPolicy(tmp_path / "run")  # the user's own run, through PPO.load
    assert loaded.steps == run.steps == model.num_timesteps
    assert loaded.observation_space == model.observation_space
    for obs in _observations(image):
        expected, _ = model.predict(normalize_observation(obs, obs_rms), deterministic=True)
        assert np.array_equal(loaded.act(obs), expected)
        assert np.array_equal(run.act(obs), expected)
    for key, rms in obs_rms.items():
        assert loaded.obs_rms is not None and loaded.obs_rms[key].count == rms.count
        assert np.array_equal(loaded.obs_rms[key].mean, rms.mean)


def test_a_checkpoint_of_a_run_exports_and_loads(tmp_path):
    _make_run(tmp_path / "run", "mlp", False)
    checkpoint = tmp_path / "run" / "checkpoints" / "step_000000000008.zip"
    assert TrainedPolicy(checkpoint).run == tmp_path / "run"
    out = export_policy(tmp_path / "run", tmp_path / "shipped", checkpoint=checkpoint)
    shipped = json.loads((out / "policy.json").read_text())
    assert shipped["checkpoint"] == str(checkpoint)
    obs = _observations(False, 1)[0]
    assert np.array_equal(TrainedPolicy(out).act(obs), TrainedPolicy(checkpoint).act(obs))


def _predicted_run(tmp_path: Path) -> Path:
    """A run trained on predicted points of the Stage I checkpoint ``stage1/best.pt``
    (never written), and the reproduce results file that made it."""
    run = tmp_path / "run"
    _make_run(run, "mlp", False)
    options = {"affordance_source": "predicted", "affordance_checkpoint": "stage1/best.pt"}
    write_json(run / "config.json", {"train": {}, "env_options": options, "seed": 0})
    write_json(
        tmp_path / "stage1.json",
        {"command": "graff affordance reproduce --out stage1", "checkpoint": "stage1/best.pt",
         "test": {"mean_iou": 0.73}},
    )  # fmt: skip
    return run


def test_a_predicted_points_policy_names_how_to_rebuild_its_stage1(tmp_path, capsys):
    run = _predicted_run(tmp_path)
    out = export_policy(run, tmp_path / "shipped", stage1=tmp_path / "stage1.json")
    record = json.loads((out / "stage1.json").read_text())
    assert record["command"] == "graff affordance reproduce --out stage1"
    assert record["checkpoint"] == "stage1/best.pt" and record["test_mean_iou"] == 0.73
    assert main(["evaluate", str(out), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "stage1/best.pt: Stage I checkpoint of" in err
    assert "rebuild it with `graff affordance reproduce --out stage1`" in err
    video = tmp_path / "episode.mp4"
    assert main(["sim", "video", "--policy", str(out), "--out", str(video)]) == 2
    assert "rebuild it with `graff affordance reproduce --out stage1`" in capsys.readouterr().err
    assert not video.exists()


def test_checkpoint_evaluations_refuse_a_run_whose_stage1_is_absent(tmp_path):
    from graff.evaluation.protocol import EvalConfig
    from graff.experiment.checkpoint_eval import evaluate_checkpoints

    run = _predicted_run(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"stage1/best\.pt: Stage I checkpoint of"):
        evaluate_checkpoints(run, EvalConfig(episodes=1))
    assert not (run / "evaluations").exists()


def test_stage1_results_of_another_checkpoint_are_refused(tmp_path):
    run = _predicted_run(tmp_path)
    write_json(tmp_path / "other.json", {"command": "x", "checkpoint": "elsewhere/best.pt"})
    with pytest.raises(ValueError, match=r"made Stage I checkpoint elsewhere/best\.pt"):
        export_policy(run, tmp_path / "shipped", stage1=tmp_path / "other.json")
    write_json(run / "config.json", {"train": {}, "env_options": {}, "seed": 0})
    with pytest.raises(ValueError, match="trained on predicted points; this one is not"):
        export_policy(run, tmp_path / "shipped", stage1=tmp_path / "stage1.json")


def _legacy_folder(tmp_path: Path) -> Path:
    """A policy folder of the old format: the run's pickles beside policy.json."""
    _make_run(tmp_path / "run", "mlp", False)
    folder = tmp_path / "legacy"
    folder.mkdir()
    for name in ("model.zip", "normalizer.pkl", "config.json"):
        shutil.copyfile(tmp_path / "run" / name, folder / name)
    (folder / "resume").mkdir()
    (folder / "resume" / "kept.zip").write_bytes(b"a training resume")
    write_json(folder / "policy.json", {"steps": 8, "note": "kept as it is"})
    return folder


def test_a_legacy_folder_converts_to_the_same_actions(tmp_path, capsys):
    folder = _legacy_folder(tmp_path)
    with pytest.raises(UnsafePolicyError, match=r"graff export --convert-legacy .*legacy"):
        TrainedPolicy(folder)
    policy, obs_rms, _, _ = load_pickled_policy(folder / "model.zip", folder / "normalizer.pkl")
    record = (folder / "policy.json").read_text()
    assert main(["export", "--convert-legacy", str(folder)]) == 0
    assert "converted" in capsys.readouterr().out
    assert not (folder / "model.zip").exists() and not (folder / "normalizer.pkl").exists()
    assert (folder / "policy.json").read_text() == record  # its notes stay
    assert (folder / "resume" / "kept.zip").read_bytes() == b"a training resume"
    converted = TrainedPolicy(folder)
    for obs in _observations(False):
        expected, _ = policy.predict(normalize_observation(obs, obs_rms), deterministic=True)
        assert np.array_equal(converted.act(obs), expected)
    with pytest.raises(FileNotFoundError, match="already converted"):
        convert_legacy_policy(folder)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["export", "--convert-legacy", "X", "--out", "Y"], "takes no RUN"),
        (["export", "RUN"], "give RUN --out FOLDER, or --convert-legacy FOLDER"),
    ],
)
def test_export_options_are_checked(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def _crafted_model_zip(path: Path, marker: Path) -> None:
    """An SB3-style model.zip whose loading (PPO.load: cloudpickle) would create ``marker``."""
    payload = base64.b64encode(cloudpickle.dumps(Payload(marker))).decode()
    data = {"policy_class": {":type:": "<class 'type'>", ":serialized:": payload}}
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps(data))


def test_a_crafted_legacy_folder_runs_nothing(tmp_path, capsys):
    folder, marker = tmp_path / "stranger", tmp_path / "pwned"
    folder.mkdir()
    write_json(folder / "policy.json", {"steps": 1})
    write_json(folder / "config.json", {"env_options": {"object": ["mug"]}})
    _crafted_model_zip(folder / "model.zip", marker)
    (folder / "normalizer.pkl").write_bytes(pickle.dumps(Payload(marker)))
    bare = tmp_path / "bare"  # only the pickles, not even a policy.json
    shutil.copytree(folder, bare)
    (bare / "policy.json").unlink()
    for spec in (folder, bare, folder / "model.zip", folder / "normalizer.pkl"):
        with pytest.raises(UnsafePolicyError, match="not loaded"):
            TrainedPolicy(spec)
    assert main(["evaluate", str(folder), "--episodes", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert str(folder) in err and "graff export --convert-legacy" in err
    assert not marker.exists()


def test_the_crafted_files_would_run_code_if_unpickled(tmp_path):
    # The control for the test above: its payloads are live for a loader that unpickles.
    marker = tmp_path / "pwned"
    _crafted_model_zip(tmp_path / "model.zip", marker)
    with pytest.raises(Exception):  # noqa: B017  (the payload ran; then SB3 gives up)
        PPO.load(tmp_path / "model.zip")
    assert marker.exists()
    marker.unlink()
    pickle.loads(pickle.dumps(Payload(marker)))
    assert marker.exists()


@pytest.mark.parametrize("how", ["pickle", "torch.save"])
def test_weights_that_are_a_pickle_payload_are_refused(tmp_path, how):
    _make_run(tmp_path / "run", "mlp", False)
    out = export_policy(tmp_path / "run", tmp_path / "shipped")
    marker = tmp_path / "pwned"
    if how == "pickle":
        (out / WEIGHTS).write_bytes(pickle.dumps({"action_net.weight": Payload(marker)}))
    else:
        torch.save({"action_net.weight": Payload(marker)}, out / WEIGHTS)
    with pytest.raises(UnsafePolicyError, match=f"{WEIGHTS}: not a file of tensors"):
        TrainedPolicy(out)
    assert not marker.exists()


def test_statistics_that_are_a_pickle_payload_are_refused(tmp_path):
    _make_run(tmp_path / "run", "mlp", False)
    out = export_policy(tmp_path / "run", tmp_path / "shipped")
    marker = tmp_path / "pwned"
    payload = np.array([Payload(marker)], dtype=object)
    np.savez(out / NORMALIZER, **{"proprio.mean": payload, "proprio.var": payload})
    with pytest.raises(UnsafePolicyError, match="not plain arrays"):
        TrainedPolicy(out)
    (out / NORMALIZER).write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(UnsafePolicyError, match="not plain arrays"):
        TrainedPolicy(out)
    assert not marker.exists()


@pytest.mark.parametrize(
    "change, message",
    [
        ({"network": "os.system"}, "unknown network"),
        ({"format": 0}, "unknown policy format"),
        ({"action_space": {"shape": [3], "dtype": "object", "low": 0, "high": 1}}, "dtype"),
        ({"net_width": 32}, "weights do not fit the network"),
    ],
)
def test_a_bad_network_description_is_a_one_line_error(tmp_path, change, message):
    _make_run(tmp_path / "run", "mlp", False)
    out = export_policy(tmp_path / "run", tmp_path / "shipped")
    description = json.loads((out / NETWORK_JSON).read_text())
    write_json(out / NETWORK_JSON, {**description, **change})
    with pytest.raises(ValueError, match=message) as err:
        TrainedPolicy(out)
    assert "\n" not in str(err.value)
