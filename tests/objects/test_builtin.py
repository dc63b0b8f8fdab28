"""The built-in procedural object library: shapes, rest poses, contact maps."""

from functools import cache

import mujoco
import numpy as np
import pytest

from graff.objects.asset import ObjectAsset, is_convex_piece
from graff.objects.builtin import CATEGORIES, builtin_names, make_builtin
from graff.sim.entities import OBJECT_BODY, add_object, add_table

SEEN = {"apple", "cell_phone", "cup", "door_knob", "flashlight", "hammer", "knife",
        "light_bulb", "mouse", "mug", "pan", "scissors", "stapler", "teapot", "toothbrush",
        "toothpaste"}  # fmt: skip
NOVEL = {"axe", "pencil", "pliers", "saucepan", "wrench"}
VESSELS = ("cup", "mug", "pan", "saucepan", "teapot")
LYING = ("flashlight", "hammer", "knife", "scissors", "toothbrush", "toothpaste", "axe", "pencil",
         "pliers", "wrench")  # fmt: skip
NAMES = builtin_names()
SEEDS = (0, 1, 2)


@cache
def built(category: str, seed: int) -> ObjectAsset:
    return make_builtin(category, seed)


def test_categories_are_contactdb_seen_and_novel_splits() -> None:
    assert set(NAMES) == SEEN | NOVEL and len(NAMES) == 21
    assert {n for n in NAMES if CATEGORIES[n].split == "seen"} == SEEN
    assert all(CATEGORIES[n].functional for n in NAMES)


def test_unknown_category_lists_the_allowed_names() -> None:
    with pytest.raises(KeyError, match=r"mug.*wrench"):
        make_builtin("spoon")


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("category", NAMES)
def test_builds_a_valid_compact_asset(category: str, seed: int) -> None:
    asset = built(category, seed)
    assert asset.name == (category if seed == 0 else f"{category}-{seed}")
    assert asset.category == category and asset.split == CATEGORIES[category].split
    assert asset.metadata["seed"] == seed
    assert set(asset.metadata["params"]) == set(CATEGORIES[category].ranges)
    assert len(asset.metadata["rgba"]) == 4
    assert asset.metadata["functional_parts"]
    assert 1 <= len(asset.pieces) < 40
    assert all(is_convex_piece(piece) and piece.is_watertight for piece in asset.pieces)
    lo, hi = asset.visual.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-6), "rests at z = 0"
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-6)
    assert max(asset.extents[:2]) <= 0.30, "fits the arm's reach"
    assert asset.extents[2] <= 0.16
    assert min(asset.extents) >= 0.005


def _longest(asset) -> float:
    """Longest side of the object's oriented box (its axis-aligned one grows with its turn)."""
    return float(max(asset.visual.bounding_box_oriented.primitive.extents))


def test_sizes_are_household_sizes() -> None:
    longest = {name: _longest(built(name, 0)) for name in NAMES}
    for name, (lo, hi) in {
        "mug": (0.1, 0.13),
        "hammer": (0.24, 0.29),
        "knife": (0.2, 0.26),
        "pan": (0.26, 0.3),
        "pencil": (0.17, 0.2),
        "apple": (0.07, 0.09),
        "cell_phone": (0.14, 0.16),
        "axe": (0.25, 0.3),
    }.items():
        assert lo <= longest[name] <= hi, name
    mug = built("mug", 0)
    assert 0.08 <= mug.extents[2] <= 0.1


@pytest.mark.parametrize("category", LYING)
def test_long_objects_lie_flat(category: str) -> None:
    asset = built(category, 0)
    assert asset.extents[2] < max(asset.extents[:2]) / 3


def _inside_any(asset: ObjectAsset, point: np.ndarray) -> bool:
    return any(bool(piece.contains([point])[0]) for piece in asset.pieces)


@pytest.mark.parametrize("category", VESSELS)
def test_vessels_are_hollow(category: str) -> None:
    asset = built(category, 0)
    # The body's axis: the centre of the base piece's footprint.
    base = next(
        p for p, name in zip(asset.pieces, asset.metadata["parts"], strict=True) if name == "base"
    )
    axis = base.bounds.mean(axis=0)
    depth = max(
        p.bounds[1, 2]
        for p, n in zip(asset.pieces, asset.metadata["parts"], strict=True)
        if n == "wall"
    )
    for z in (0.4, 0.7):
        assert not _inside_any(asset, np.array([axis[0], axis[1], z * depth])), "interior is empty"
    assert _inside_any(asset, np.array([axis[0], axis[1], base.bounds[1, 2] / 2])), "base is solid"


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("category", NAMES)
def test_affordance_region_is_on_the_functional_part(category: str, seed: int) -> None:
    asset = built(category, seed)
    region = asset.affordance_mask
    assert region.sum() >= 50
    assert asset.functional[region].mean() > 0.8


def _rest(asset: ObjectAsset, steps: int) -> dict[str, float]:
    """Drop-free rest on the table at 2 ms: rotation (deg), drift (m), lowest z, speeds."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    add_table(spec)
    add_object(spec, asset, mass=1.0, scale=1.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body(OBJECT_BODY).id
    pos0, quat0 = data.xpos[body].copy(), data.xquat[body].copy()
    mujoco.mj_step(model, data, nstep=steps)
    turn = abs(float(np.dot(quat0, data.xquat[body])))
    rotation = np.degrees(2 * np.arccos(min(1.0, turn)))
    frame = data.xmat[body].reshape(3, 3)
    lowest = min(
        float((piece.vertices @ frame.T + data.xpos[body])[:, 2].min()) for piece in asset.pieces
    )
    return {
        "rotation_deg": rotation,
        "drift": float(np.linalg.norm(data.xpos[body] - pos0)),
        "lowest": lowest,
        "speed": float(np.linalg.norm(data.qvel[:3])),
        "spin": float(np.linalg.norm(data.qvel[3:6])),
    }


@pytest.mark.parametrize("category", NAMES)
def test_rests_still_on_the_table(category: str) -> None:
    # 200 env steps = 1000 physics steps of 2 ms, 1 kg, from the asset's rest pose.
    rest = _rest(built(category, 0), steps=1000)
    assert rest["rotation_deg"] < 2.0, rest
    assert rest["drift"] < 0.002, rest
    assert rest["lowest"] > -0.002, rest
    assert rest["speed"] < 1e-3 and rest["spin"] < 1e-2, rest


@pytest.mark.parametrize("category", NAMES)
def test_other_seeds_rest_too(category: str) -> None:
    for seed in SEEDS[1:]:
        rest = _rest(built(category, seed), steps=300)
        assert rest["rotation_deg"] < 2.0 and rest["drift"] < 0.002, (seed, rest)
        assert rest["lowest"] > -0.002, (seed, rest)


def test_same_seed_same_object_and_contact() -> None:
    first, second = make_builtin("mug", 7), make_builtin("mug", 7)
    np.testing.assert_array_equal(first.visual.vertices, second.visual.vertices)
    np.testing.assert_array_equal(first.contact, second.contact)
    other = make_builtin("mug", 8)
    assert first.metadata["params"] != other.metadata["params"]
    assert not np.array_equal(first.visual.vertices, other.visual.vertices)


def test_fewer_participants_still_gives_a_contact_map() -> None:
    asset = make_builtin("hammer", 0, n_participants=5)
    assert asset.metadata["contact_participants"] == 5
    assert asset.affordance_mask.any()
