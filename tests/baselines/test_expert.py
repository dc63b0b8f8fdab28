"""The scripted expert: it lifts a simple object, and ``graff expert run`` reports it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import trimesh

from graff.baselines.expert import ExpertConfig, ScriptedExpert
from graff.baselines.expert.config import PLAN_EDGE
from graff.baselines.expert.controller import PLAN_STATUSES, plan_status
from graff.baselines.expert.planning import planning_vertices
from graff.cli import main
from graff.evaluation.failures import FAILURE_REASONS
from graff.evaluation.protocol import EvalConfig, run_episode
from graff.objects.asset import ObjectAsset
from graff.objects.parts import Part, assemble, box, place
from graff.sim import task
from graff.sim.config import ConfigError


@pytest.fixture(scope="module")
def block_folder(block: ObjectAsset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shared test block saved as an asset folder (the CLI takes object paths)."""
    return block.save(tmp_path_factory.mktemp("objects") / "block")


@pytest.mark.parametrize("yaw", [0.0, 90.0])
def test_expert_lifts_a_block(block: ObjectAsset, yaw: float) -> None:
    env = gym.make("graff/Grasp-v0", object=block)
    expert = ScriptedExpert(env)
    outcome = run_episode(env, expert, seed=0, yaw=yaw, config=EvalConfig(stability=False))
    env.close()
    assert expert.plan is not None and expert.plan.feasible
    assert outcome.success, f"not held for the last 50 steps (held {outcome.held_steps})"
    assert not outcome.unstable
    assert outcome.failure is None and outcome.plan == "rehearsed"


def test_a_grasp_that_cannot_fit_is_reported_infeasible_not_silently_tried(
    block: ObjectAsset,
) -> None:
    # With 20 cm to spare between the open tips, no object fits: no candidate is feasible.
    env = gym.make("graff/Grasp-v0", object=block)
    expert = ScriptedExpert(env, ExpertConfig(rehearsals=0, tip_margin=0.2))
    outcome = run_episode(env, expert, seed=0, yaw=0.0, config=EvalConfig(stability=False))
    env.close()
    assert expert.plan is not None and not expert.plan.feasible
    assert expert.plan_status == outcome.plan == "infeasible"
    assert (outcome.failure is None) == outcome.success
    assert outcome.success or outcome.failure in FAILURE_REASONS


def test_plan_status_names_how_the_grasp_was_chosen() -> None:
    fits, misfits = SimpleNamespace(feasible=True), SimpleNamespace(feasible=False)
    assert plan_status([fits], fits, rehearsals=4) == "rehearsed"
    assert plan_status([misfits, fits], None, rehearsals=4) == "none_held"
    assert plan_status([misfits, fits], None, rehearsals=0) == "unrehearsed"
    assert plan_status([misfits], None, rehearsals=4) == "infeasible"
    assert set(PLAN_STATUSES) == {"rehearsed", "none_held", "unrehearsed", "infeasible"}


def test_plan_is_on_the_affordance_region(block: ObjectAsset) -> None:
    env = gym.make("graff/Grasp-v0", object=block)
    env.reset(seed=0, options={"yaw": 30.0})
    expert = ScriptedExpert(env)
    expert.reset()
    points = env.unwrapped.affordance_points()
    assert expert.plan is not None
    nearest = np.linalg.norm(points - expert.plan.centre, axis=1).min()
    assert nearest < 1e-9 or np.allclose(expert.plan.centre, points.mean(axis=0))
    assert expert.plan.pregrasp[2] > expert.plan.grasp[2]
    env.close()


def test_act_before_reset_is_an_error(block: ObjectAsset) -> None:
    env = gym.make("graff/Grasp-v0", object=block)
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        ScriptedExpert(env).act()
    env.close()


def test_expert_run_json_matches_graff_evaluate(
    block_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--objects", str(block_folder), "--episodes", "1", "--json", "--no-progress"]
    video = tmp_path / "videos"
    assert main(["expert", "run", *common, "--video", str(video)]) == 0
    ran = json.loads(capsys.readouterr().out)
    assert main(["evaluate", "expert", *common]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert ran.pop("expert") == {
        "rehearsals": ExpertConfig.rehearsals,
        "rolls": list(ExpertConfig.rolls),
    }
    assert ran == evaluated
    row = ran["per_object"]["block"]
    assert row["success"] == 1.0 and row["episodes"] == 1
    assert (video / "block-0.mp4").stat().st_size > 0


@pytest.mark.slow
def test_an_expert_run_in_two_processes_gives_the_results_of_one(
    block_folder: Path, tmp_path: Path
) -> None:
    def run(workers: int) -> dict:
        out = tmp_path / f"workers{workers}"
        command = ["expert", "run", "--objects", str(block_folder), "--episodes", "3"]
        assert main([*command, "--no-progress", "--workers", str(workers), "--out", str(out)]) == 0
        result = json.loads((out / "results.json").read_text())
        result["episodes"] = (out / "episodes.csv").read_text()
        return {k: v for k, v in result.items() if k != "command"}

    one, two = run(1), run(2)
    yaws = [line.split(",")[1] for line in two["episodes"].splitlines()[1:]]
    assert yaws == ["0.0", "90.0", "180.0"]  # in protocol order
    assert two == one


def test_an_interrupted_expert_run_resumes_from_its_journal(
    block_folder: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import graff.evaluation.protocol as protocol

    def args(out: Path) -> list[str]:
        return ["expert", "run", "--objects", str(block_folder), "--episodes", "2",
                "--no-stability", "--no-progress", "--out", str(out)]  # fmt: skip

    assert main(args(tmp_path / "straight")) == 0
    real_episode, calls = protocol.run_episode, []

    def dies_on_the_second_episode(*a, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_episode(*a, **kw)

    monkeypatch.setattr(protocol, "run_episode", dies_on_the_second_episode)
    with pytest.raises(KeyboardInterrupt):
        main(args(tmp_path / "resumed"))
    assert len(list((tmp_path / "resumed").glob("episodes.partial.*.jsonl"))) == 1
    calls.clear()
    assert main(args(tmp_path / "resumed")) == 0
    assert len(calls) == 1, "the finished episode is not run again"
    straight, resumed = (
        json.loads((tmp_path / name / "results.json").read_text())
        for name in ("straight", "resumed")
    )
    assert {k: v for k, v in resumed.items() if k != "command"} == {
        k: v for k, v in straight.items() if k != "command"
    }
    assert not list((tmp_path / "resumed").glob("episodes.partial.*")), "journal left behind"
    # A journal left by other settings is refused with a one-line error.
    (tmp_path / "resumed" / "episodes.partial.0.jsonl").write_text('{"policy": "random"}\n')
    assert main(args(tmp_path / "resumed")) == 2


def test_expert_run_rejects_bad_counts(block_folder: Path) -> None:
    args = ["expert", "run", "--objects", str(block_folder), "--no-progress"]
    assert main([*args, "--episodes", "0"]) == 2
    assert main([*args, "--video-episodes", "0", "--video", "v"]) == 2


def _episode(env: gym.Env, expert: ScriptedExpert, seed: int, yaw: float, plan=None):
    """Run one episode from ``reset``; returns the per-step success flags and final qpos."""
    obs, _ = env.reset(seed=seed, options={"yaw": yaw})
    expert.reset(plan)
    held = []
    for _ in range(task.episode_steps(env)):
        obs, _, _, _, info = env.step(expert.act(obs))
        held.append(bool(info["held"]))
    return held, env.unwrapped.data.qpos.copy()


def test_rehearsal_finds_a_grasp_the_ranking_misses() -> None:
    # The mug at 180 degrees: the best-ranked grasp loses the mug; a rehearsed one holds it.
    env = gym.make("graff/Grasp-v0", object="mug")
    yaw = 180.0
    untried, _ = _episode(env, ScriptedExpert(env, ExpertConfig(rehearsals=0)), 4, yaw)
    expert = ScriptedExpert(env)
    rehearsed, _ = _episode(env, expert, 4, yaw)
    env.close()
    assert not all(untried[-50:])
    assert all(rehearsed[-50:])
    assert expert.plan is not None


def test_rehearsing_leaves_the_episode_as_executing_the_plan_would(block: ObjectAsset) -> None:
    env = gym.make("graff/Grasp-v0", object=block)
    expert = ScriptedExpert(env)
    held, qpos = _episode(env, expert, 0, 60.0)
    again, qpos_again = _episode(
        env, ScriptedExpert(env, ExpertConfig(rehearsals=0)), 0, 60.0, plan=expert.plan
    )
    env.close()
    assert held == again
    np.testing.assert_array_equal(qpos, qpos_again)


def test_rehearsals_must_be_non_negative() -> None:
    with pytest.raises(ValueError, match="rehearsals"):
        ExpertConfig(rehearsals=-1)


def test_phases_follow_each_other_in_order(block: ObjectAsset) -> None:
    from graff.baselines.expert import Phase

    env = gym.make("graff/Grasp-v0", object=block)
    obs, _ = env.reset(seed=0, options={"yaw": 0.0})
    expert = ScriptedExpert(env, ExpertConfig(rehearsals=0))
    expert.reset()
    seen = []
    for _ in range(task.episode_steps(env)):
        obs, *_ = env.step(expert.act(obs))
        if not seen or seen[-1] is not expert.phase:
            seen.append(expert.phase)
    env.close()
    assert seen == list(Phase)


def test_rolled_grasps_approach_along_the_palm_normal() -> None:
    from graff.baselines.expert import HandGeometry, grasp_candidates
    from graff.baselines.expert.config import NEUTRAL_PALM
    from graff.baselines.expert.planning import palm_rotation

    env = gym.make("graff/Grasp-v0", object="mug")
    env.reset(seed=0, options={"yaw": 200.0})
    config = ExpertConfig(rolls=(-0.6,))
    hand = HandGeometry.measure(env.unwrapped.model, config.open_hand)
    plans = grasp_candidates(env, config, hand)
    env.close()
    assert {plan.roll for plan in plans} == {0.0, -0.6}
    for plan in plans:
        normal = plan.rotation[:, 1]
        np.testing.assert_allclose(normal[2], np.cos(plan.roll), atol=1e-12)
        # Fingers' axis as palm down at the same yaw; the grasp on the normal through the centre.
        np.testing.assert_allclose(plan.rotation[:, 2], palm_rotation(plan.yaw)[:, 2], atol=1e-12)
        np.testing.assert_allclose(np.cross(plan.grasp - plan.centre, normal), 0.0, atol=1e-12)
        np.testing.assert_allclose(plan.pregrasp - plan.grasp, config.pregrasp_height * normal)
    down = next(plan for plan in plans if plan.roll == 0.0)
    yaw = down.yaw
    c, s = np.cos(yaw), np.sin(yaw)
    np.testing.assert_allclose(
        down.rotation, np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ NEUTRAL_PALM
    )


def test_a_rolled_palm_takes_a_handle_no_palm_down_grasp_holds() -> None:
    # The mug at 192 degrees: none of the three best palm-down grasps holds it; rolled
    # 0.35 rad, one does.
    env = gym.make("graff/Grasp-v0", object="mug")
    yaw = 192.0
    down, _ = _episode(env, ScriptedExpert(env, ExpertConfig(rehearsals=3, rolls=(0.0,))), 0, yaw)
    expert = ScriptedExpert(env, ExpertConfig(rehearsals=3, rolls=(-0.35,)))
    rolled, _ = _episode(env, expert, 0, yaw)
    env.close()
    assert not all(down[-50:])
    assert all(rolled[-50:])
    assert expert.plan is not None and expert.plan.roll == -0.35


def test_the_planner_sees_the_faces_of_a_coarse_mesh_not_only_its_corners() -> None:
    coarse = trimesh.creation.box(extents=[0.2, 0.1, 0.05])  # 8 vertices, 20 cm edges
    points = planning_vertices(coarse, scale=1.0)
    assert len(points) > 100
    assert np.allclose(np.abs(points).max(axis=0), [0.1, 0.05, 0.025])  # on the box
    # every point of the top face lies within PLAN_EDGE of a planning point
    grid = np.stack(np.meshgrid(np.linspace(-0.1, 0.1, 9), np.linspace(-0.05, 0.05, 5)), -1)
    top = np.c_[grid.reshape(-1, 2), np.full(45, 0.025)]
    gaps = np.linalg.norm(top[:, None] - points[None], axis=-1).min(axis=1)
    assert gaps.max() <= PLAN_EDGE
    dense = trimesh.creation.icosphere(subdivisions=4, radius=0.03)  # edges under 1 cm
    np.testing.assert_array_equal(planning_vertices(dense, 1.0), dense.vertices)


def test_an_object_without_a_contact_map_is_planned_over_its_whole_surface(
    block: ObjectAsset,
) -> None:
    bare = dataclasses.replace(block, name="bare", contact=None, functional=None)
    with pytest.raises(ConfigError, match="'surface'"):
        gym.make("graff/Grasp-v0", object=bare)
    env = gym.make("graff/Grasp-v0", object=bare, affordance_source="surface")
    env.reset(seed=0)
    points = env.unwrapped.affordance_points()
    # spread over the whole block, cap included, not over a region
    assert np.ptp(points[:, 2]) > 0.1 and np.ptp(points[:, 0]) > 0.05
    expert = ScriptedExpert(env)
    outcome = run_episode(env, expert, seed=0, yaw=0.0, config=EvalConfig(stability=False))
    env.close()
    assert outcome.success and outcome.plan == "rehearsed"
    assert np.isnan(outcome.affordance_distance) and not outcome.functional


def test_expert_run_plans_an_object_without_a_contact_map_over_its_surface(
    block: ObjectAsset, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bare = dataclasses.replace(block, name="bare", contact=None, functional=None)
    folder = str(bare.save(tmp_path / "bare"))
    common = ["expert", "run", "--objects", folder, "--episodes", "1", "--no-stability"]
    assert main([*common, "--json", "--no-progress"]) != 0
    assert "'surface'" in capsys.readouterr().err
    assert main([*common, "--affordance-source", "surface", "--json", "--no-progress"]) == 0
    row = json.loads(capsys.readouterr().out)["per_object"]["bare"]
    assert row["success"] == 1.0 and row["functionality"] is None  # no true region to judge


def _post() -> ObjectAsset:
    """A 4 x 4 x 24 cm post standing upright (above the open fingertips at the start), its
    top third the affordance region."""
    parts = [
        Part("post", box([0.04, 0.04, 0.16])),
        Part("top", place(box([0.04, 0.04, 0.08]), [0.0, 0.0, 0.12]), functional=True),
    ]
    return assemble("post", "post", "seen", parts, contact=lambda v, f: f.astype(float))


def test_over_a_tall_object_the_approach_rises_first_and_touches_nothing(
    block: ObjectAsset,
) -> None:
    env = gym.make("graff/Grasp-v0", object=block)
    expert = ScriptedExpert(env, ExpertConfig(rehearsals=0))
    env.reset(seed=0, options={"yaw": 0.0})
    expert.reset()
    assert expert._q_via is None  # a low object: the straight approach, as before
    env = gym.make("graff/Grasp-v0", object=_post())
    expert = ScriptedExpert(env, ExpertConfig(rehearsals=0))
    env.reset(seed=0, options={"yaw": 0.0})
    expert.reset()
    assert expert._q_via is not None
    for _ in range(expert.config.approach_steps):
        *_, info = env.step(expert.act())
        assert info["hand_object_contacts"] == 0
    assert float(env.unwrapped.object_pose()[1][2, 2]) > 0.99  # still upright
