"""GRAFF's policy network as a Stable-Baselines3 features extractor (Sec. III-B).

Image stream: conv 32@8x8 stride 4, 64@4x4 stride 3, 32@3x3 stride 1, then a 512-unit layer,
ReLU after each. State stream: a 2-layer MLP [512, 512] over proprioception and distances,
concatenated. The two are concatenated; the actor (Gaussian over the 30 actions) and critic
heads of [512, 512] are SB3's ``net_arch``, see :data:`POLICY_KWARGS`.
"""

from __future__ import annotations

from typing import cast

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from graff.policy.config import NETWORKS

STATE_KEYS = ("proprio", "distances", "targets")
HIDDEN = 512


class GraffExtractor(BaseFeaturesExtractor):
    """Features of GRAFF's observation: CNN over ``image``, MLP over the state streams.

    Works for any subset of the streams; SB3 hands the image channels-first, scaled to [0, 1].
    """

    def __init__(self, observation_space: gym.spaces.Dict) -> None:
        keys = set(observation_space.spaces)
        boxes = cast(dict[str, gym.spaces.Box], observation_space.spaces)
        state_keys = [k for k in STATE_KEYS if k in keys]
        if not keys <= {"image", *STATE_KEYS}:
            raise ValueError(f"GraffExtractor: unknown observation streams {sorted(keys)}")
        features_dim = (HIDDEN if "image" in keys else 0) + (HIDDEN if state_keys else 0)
        super().__init__(observation_space, features_dim=features_dim)
        self.state_keys = state_keys
        self.cnn: nn.Module | None = None
        if "image" in keys:
            channels, height, width = boxes["image"].shape
            conv = nn.Sequential(
                nn.Conv2d(channels, 32, kernel_size=8, stride=4),
                nn.ReLU(),
                nn.Conv2d(32, 64, kernel_size=4, stride=3),
                nn.ReLU(),
                nn.Conv2d(64, 32, kernel_size=3, stride=1),
                nn.ReLU(),
                nn.Flatten(),
            )
            with torch.no_grad():
                flat = conv(torch.zeros(1, channels, height, width)).shape[1]
            self.cnn = nn.Sequential(conv, nn.Linear(flat, HIDDEN), nn.ReLU())
        self.mlp: nn.Module | None = None
        if state_keys:
            size = sum(int(boxes[k].shape[0]) for k in state_keys)
            self.mlp = nn.Sequential(
                nn.Linear(size, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU()
            )

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = []
        if self.cnn is not None:
            parts.append(self.cnn(observations["image"]))
        if self.mlp is not None:
            parts.append(self.mlp(torch.cat([observations[k] for k in self.state_keys], dim=1)))
        return torch.cat(parts, dim=1)


def policy_kwargs(network: str = "graff", width: int = HIDDEN) -> dict:
    """``policy_kwargs`` for SB3's ``MultiInputPolicy`` (see ``graff.policy.config.NETWORKS``)."""
    if network == "graff":
        return {
            "features_extractor_class": GraffExtractor,
            "net_arch": {"pi": [HIDDEN, HIDDEN], "vf": [HIDDEN, HIDDEN]},
            "activation_fn": nn.ReLU,
        }
    if network == "mlp":
        return {"net_arch": {"pi": [width, width], "vf": [width, width]}, "activation_fn": nn.Tanh}
    raise ValueError(f"unknown network {network!r}; allowed: {', '.join(NETWORKS)}")


POLICY_KWARGS = policy_kwargs("graff")
"""``policy_kwargs`` for SB3's ``MultiInputPolicy``: GRAFF's extractor and heads."""
