"""The entry point of ``graff/Grasp-v0``: the simulator plus, when asked for, Stage I.

``gym.make("graff/Grasp-v0", affordance_source="predicted", affordance_checkpoint=PATH)``
needs the affordance predictor, which lives a layer above the simulator. This module sits
above both and hands the predictor to :class:`~graff.sim.grasp_env.GraspEnv`, so the
simulator never imports Stage I.
"""

from __future__ import annotations

from typing import Any

from graff.sim.config import ConfigError, EnvConfig
from graff.sim.grasp_env import GraspEnv


def make_grasp_env(
    render_mode: str | None = None, affordance_source: Any = None, **options: Any
) -> GraspEnv:
    """Build ``GraspEnv``; with ``affordance_source="predicted"``, with Stage I's predictor."""
    wanted = affordance_source if isinstance(affordance_source, str) else None
    wanted = wanted or options.get("affordance_source")
    predictor = None
    if wanted == "predicted":
        checkpoint = options.get("affordance_checkpoint")
        if not checkpoint:
            raise ConfigError("affordance_source='predicted' needs affordance_checkpoint=PATH")
        from graff.affordance.source import PredictedSource  # Stage I: torch, only if asked

        points = options.get("num_affordance_points", EnvConfig.num_affordance_points)
        predictor = PredictedSource(checkpoint, points)
    return GraspEnv(
        render_mode=render_mode,
        affordance_source=affordance_source,
        predictor=predictor,
        **options,
    )


make_grasp_env.metadata = GraspEnv.metadata  # type: ignore[attr-defined]  (read by gym.make)
