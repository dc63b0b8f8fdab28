"""PPOConfig.update_threads: the gradient updates' thread count, the rollouts' kept."""

import pytest
import torch

from graff.policy.config import PPOConfig, TrainConfigError
from graff.policy.train import use_update_threads


class _Model:
    def __init__(self) -> None:
        self.seen: list[int] = []

    def train(self) -> None:
        self.seen.append(torch.get_num_threads())


def test_updates_run_on_their_threads_and_the_rollouts_keep_theirs():
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        model = _Model()
        use_update_threads(model, PPOConfig(torch_threads=1, update_threads=2))  # type: ignore[arg-type]
        model.train()
        assert model.seen == [2]
        assert torch.get_num_threads() == 1
        unchanged = _Model()
        use_update_threads(unchanged, PPOConfig(torch_threads=1))  # type: ignore[arg-type]
        unchanged.train()
        assert unchanged.seen == [1]
    finally:
        torch.set_num_threads(before)


def test_update_threads_must_be_positive():
    with pytest.raises(TrainConfigError, match="update_threads must be a positive integer"):
        PPOConfig(update_threads=0)
