"""``graff affordance reproduce``: which sets a model is trained and scored on."""

from pathlib import Path

import numpy as np
import pytest

from graff.affordance import experiment as exp
from graff.affordance.experiment import Experiment, reproduce
from graff.affordance.storage import SplitData

ONE_SAMPLE = SplitData(
    np.zeros((1, 8, 8, 3), np.uint8), np.ones((1, 8, 8), bool),
    [{"object": "a", "object_split": "seen"}],
)  # fmt: skip


@pytest.fixture
def fake_stage(monkeypatch, tmp_path):
    """Record renders and evaluations instead of rendering and training."""
    rendered: dict[str, dict] = {}
    scored: list[tuple[str, str]] = []

    def render(objects, out_dir, split="instance", **kwargs):
        rendered[Path(out_dir).name] = {"objects": list(objects), "split": split, **kwargs}
        return {"counts": {split: len(objects)}, "render_time_s": 0.0}

    def evaluate(checkpoint, data_dir, split):
        scored.append((Path(data_dir).name, split))
        return {"mean_iou": 0.5}, ONE_SAMPLE, None

    monkeypatch.setattr(exp, "render_dataset", render)
    monkeypatch.setattr(exp, "train", lambda *a, **k: {
        "train_time_s": 1.0, "best_val_iou": 0.5, "precision": "fp32",
    })  # fmt: skip
    monkeypatch.setattr(exp, "evaluate", evaluate)
    monkeypatch.setattr(exp, "pick_examples", lambda data, preds: [])
    monkeypatch.setattr(exp, "save_figure", lambda path, panels, columns: path)
    monkeypatch.setattr(exp, "contactdb_names", lambda root=None: ["apple", "mug"])
    monkeypatch.setattr(
        exp, "expand_objects", lambda names, root=None: [f"{n}-object" for n in names]
    )
    return rendered, scored, tmp_path


def test_builtin_model_is_scored_on_its_splits_and_every_evaluation_set(fake_stage) -> None:
    rendered, scored, tmp = fake_stage
    results = reproduce(Experiment(), tmp / "x", tmp / "r.json")
    assert rendered["seen"]["split"] == "sample"
    assert scored == [
        ("seen", "test"), ("seen", "train"), ("novel", "test"), ("instances", "test"),
        ("contactdb", "test"),
    ]  # fmt: skip
    held_out = rendered["instances"]["objects"]
    assert "seen-object-1" in held_out and not any(name.endswith("-0") for name in held_out)
    assert {"test", "train", "novel", "instances", "contactdb"} <= set(results)
    assert results["train_config"]["precision"] == "fp32"  # as training resolved "auto"
    assert (tmp / "r.json").exists()


def test_training_views_are_shared_by_the_objects_unless_given(fake_stage) -> None:
    rendered, _, tmp = fake_stage
    results = reproduce(Experiment(), tmp / "x", tmp / "r.json")
    assert rendered["seen"]["n_per_object"] == exp.TRAIN_VIEWS  # one (fake) object
    assert results["experiment"]["per_object"] == exp.TRAIN_VIEWS
    # A full 8x8 mask survives the stride-4 resolution exactly.
    assert results["test_stride_ceiling"]["mean_iou"] == 1.0
    results = reproduce(Experiment(per_object=7), tmp / "y", tmp / "r.json")
    assert rendered["seen"]["n_per_object"] == 7 and results["experiment"]["per_object"] == 7


def test_threads_reach_training_and_are_recorded(fake_stage) -> None:
    _, _, tmp = fake_stage
    assert reproduce(Experiment(), tmp / "x", tmp / "r.json")["train_config"]["threads"] == 2
    results = reproduce(Experiment(threads=1), tmp / "y", tmp / "r.json")
    assert results["train_config"]["threads"] == 1 and results["experiment"]["threads"] == 1
    from graff.affordance.train import TrainConfig

    with pytest.raises(ValueError, match="threads must be >= 1"):
        TrainConfig(threads=0)


def test_contactdb_model_trains_on_the_scans_split_by_view(fake_stage) -> None:
    rendered, scored, tmp = fake_stage
    reproduce(Experiment(train_on="contactdb"), tmp / "x", tmp / "r.json")
    assert rendered["contactdb"]["split"] == "sample"
    assert rendered["contactdb"]["objects"] == ["contactdb-object"]
    assert ("contactdb", "test") in scored and ("contactdb", "train") in scored
    assert "seen" not in rendered


def test_contactdb_model_without_the_data_is_a_clear_error(fake_stage, monkeypatch) -> None:
    monkeypatch.setattr(exp, "contactdb_names", lambda root=None: [])
    with pytest.raises(FileNotFoundError, match="ContactDB folder"):
        reproduce(Experiment(train_on="contactdb"), fake_stage[2] / "x", fake_stage[2] / "r.json")


def test_unknown_training_set_is_rejected() -> None:
    with pytest.raises(ValueError, match="builtin, contactdb"):
        Experiment(train_on="ycb")


def test_cosine_learning_rate_decays_from_the_peak_to_zero() -> None:
    from graff.affordance.train import TrainConfig, epoch_lr

    config = TrainConfig(lr=1e-3, lr_schedule="cosine", epochs=10)
    assert epoch_lr(config, 0) == pytest.approx(1e-3)
    assert epoch_lr(config, 5) == pytest.approx(5e-4)
    assert 0 < epoch_lr(config, 9) < 3e-5
    assert epoch_lr(TrainConfig(lr=1e-3, epochs=10), 9) == 1e-3
    with pytest.raises(ValueError, match="constant, cosine"):
        TrainConfig(lr_schedule="step")
