"""graff bench: the training benchmark runs graff's training path and reports its ratio."""

from __future__ import annotations

import pytest

from graff.bench import format_training, run, training_benchmark


@pytest.mark.slow
def test_training_benchmark_compares_ppo_with_the_same_envs_alone():
    variants = {"inline_envs=1": {"parallel": "inline", "inline_envs": 1}}
    result = training_benchmark(preset="smoke", updates=1, variants=variants)
    assert result["envs"] == 2 and 1 <= result["workers"] <= 2
    assert result["env_steps_per_s"] > 0 and result["training_steps_per_s"] > 0
    ratio = result["training_steps_per_s"] / result["env_steps_per_s"]
    assert result["learning_overhead"] == pytest.approx(1 - ratio)
    assert result["baseline"] == {"parallel": "processes", "update_threads": 1}
    speedup = result["training_steps_per_s"] / result["baseline_training_steps_per_s"]
    assert result["speedup_vs_baseline"] == pytest.approx(speedup)
    assert "learning overhead" in format_training(result)
    assert "speed-up vs baseline" in format_training(result)
    variant = result["variants"]["inline_envs=1"]
    assert variant["speedup_vs_baseline"] == pytest.approx(
        variant["training_steps_per_s"] / result["baseline_training_steps_per_s"]
    )
    assert "inline_envs=1" in format_training(result)


def test_unknown_benchmarks_are_refused():
    with pytest.raises(ValueError, match=r"unknown benchmark\(s\) \['gpu'\]"):
        run(("gpu",))


def test_env_benchmark_compares_fast_physics_with_paper_physics():
    from graff.bench import env_benchmark, format_env

    result = env_benchmark(steps=100)
    assert result["physics"] == "fast" and result["action_mode"] == "delta"
    assert result["raw_physics_steps_per_s"] > 0 and result["raw_physics_paper_steps_per_s"] > 0
    ratio = result["raw_physics_steps_per_s"] / result["raw_physics_paper_steps_per_s"]
    assert result["ratio_raw_vs_paper_physics"] == pytest.approx(ratio)
    assert 0 < result["support_contacts"] < result["support_contacts_paper"]
    assert "physics='paper'" in format_env(result)
