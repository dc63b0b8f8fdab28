"""An interrupted evaluation resumes from its episode journal and gives the same result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from graff.evaluation.journal import EpisodeJournal, JournalMismatchError
from graff.evaluation.metrics import EpisodeOutcome
from graff.evaluation.protocol import EvalConfig, evaluate

STATE = {"obs": ("proprio", "distances")}
CONFIG = EvalConfig(episodes=3, stability=False)
SETTINGS = {"policy": "wiggle", "config": "three episodes"}


class Interrupted(Exception):
    pass


def wiggle(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Deterministic in the observation, so each episode's outcome depends on its seed."""
    return 0.8 * np.sin(7.0 * obs["proprio"][:30] + 1.0)


class CountingWiggle:
    """:func:`wiggle`, counting the episodes it starts; raises :class:`Interrupted` at the
    start of episode ``stop_after`` (0-based) when given."""

    def __init__(self, started: list[int], stop_after: int | None = None) -> None:
        self.started, self.stop_after = started, stop_after

    def reset(self) -> None:
        if self.stop_after is not None and len(self.started) == self.stop_after:
            raise Interrupted
        self.started.append(len(self.started))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return wiggle(obs)


def counting_factory(started: list[int], stop_after: int | None = None):
    return lambda env: CountingWiggle(started, stop_after)


def test_an_interrupted_evaluation_resumes_with_the_same_result(block, tmp_path: Path) -> None:
    straight = evaluate(counting_factory([]), [block], STATE, CONFIG, progress=False)

    path = tmp_path / "journal.jsonl"
    first: list[int] = []
    with pytest.raises(Interrupted):
        evaluate(
            counting_factory(first, stop_after=2), [block], STATE, CONFIG, False,
            EpisodeJournal(path, SETTINGS),
        )  # fmt: skip
    assert len(first) == 2 and len(EpisodeJournal(path, SETTINGS)) == 2

    second: list[int] = []
    resumed = evaluate(
        counting_factory(second), [block], STATE, CONFIG, False, EpisodeJournal(path, SETTINGS)
    )
    assert len(second) == 1, "only the episode the interruption lost runs again"
    assert resumed.to_json() == straight.to_json()

    def no_policy(env):
        raise AssertionError("an object the journal completes needs no env or policy")

    again = evaluate(no_policy, [block], STATE, CONFIG, False, EpisodeJournal(path, SETTINGS))
    assert again.to_json() == straight.to_json()


def test_a_journal_of_other_settings_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "journal.jsonl"
    EpisodeJournal(path, SETTINGS)
    with pytest.raises(JournalMismatchError, match="other settings; delete it"):
        EpisodeJournal(path, {**SETTINGS, "config": "four episodes"})


def test_a_torn_last_line_is_dropped_and_that_episode_reruns(tmp_path: Path) -> None:
    path = tmp_path / "journal.jsonl"
    journal = EpisodeJournal(path, SETTINGS)
    outcome = EpisodeOutcome("block", 90.0, 0, True, True, True, 60, 80, 0.02, 12.5, False)
    journal.add(outcome)
    with path.open("a") as f:
        f.write(json.dumps(outcome.as_row())[:20])  # the process died mid-line
    reopened = EpisodeJournal(path, SETTINGS)
    assert len(reopened) == 1 and reopened.get("block", 0) == outcome
    assert reopened.get("block", 1) is None
    reopened.add(EpisodeOutcome("block", 180.0, 1, False, False, False, 0, 3, 0.2, -4.0, False))
    assert len(EpisodeJournal(path, SETTINGS)) == 2
