"""DAPG's settings (torch-free, so the CLI can build its options without importing torch)."""

from __future__ import annotations

from dataclasses import dataclass

DEMO_OBS_NOISE = 0.1
"""Default noise on the normalised demo observations (:class:`DemoData`)."""


@dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning pretraining.

    Attributes:
        epochs: passes over the demonstration pairs (0: no pretraining).
        batch_size: pairs per gradient step.
        learning_rate: Adam's learning rate.
    """

    epochs: int = 200
    batch_size: int = 256
    learning_rate: float = 1e-3


@dataclass(frozen=True)
class DAPGConfig:
    """The demo term of DAPG's fine-tuning objective (paper: lambda0 = 0.1, lambda1 = 0.95).

    Attributes:
        lambda0: initial weight of the demo term.
        lambda1: its decay per PPO iteration (rollout + update).
        demo_batch_size: demo pairs per PPO minibatch (default: PPO's minibatch size).
        scale_by_advantage: multiply the weight by the minibatch's max |advantage|.
    """

    lambda0: float = 0.1
    lambda1: float = 0.95
    demo_batch_size: int | None = None
    scale_by_advantage: bool = True

    def weight(self, iteration: int, advantage_scale: float = 1.0) -> float:
        """``w_k = lambda0 * lambda1**k`` times ``advantage_scale`` (when scaling by it)."""
        scale = advantage_scale if self.scale_by_advantage else 1.0
        return self.lambda0 * self.lambda1**iteration * scale
