"""The ``graff`` entry point as a shell sees it."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_a_closed_pipe_ends_quietly():
    """`graff sim info | head -1`: the reader leaves early, and graff stops without a
    traceback, with the shell's status for a closed pipe."""
    process = subprocess.Popen(
        [sys.executable, "-m", "graff.cli", "sim", "info"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    process.stdout.close()  # before graff has written anything: its first write fails
    _, stderr = process.communicate(timeout=120)
    assert b"Traceback" not in stderr, stderr.decode()
    assert process.returncode == 141


@pytest.mark.slow
def test_sim_video_records_a_trained_policy_in_its_training_env(tmp_path, capsys):
    import json
    from pathlib import Path

    from graff.cli import main

    policy = Path(__file__).parents[1] / "policies" / "graff-papermug"
    out = tmp_path / "episode.mp4"
    assert main(["sim", "video", "--policy", str(policy), "--yaw", "300", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 200 and out.stat().st_size > 10_000


def test_sim_video_names_a_missing_policy(capsys):
    from graff.cli import main

    assert main(["sim", "video", "--policy", "runs/no-such-run"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such policy" in err[0] and "expert, random, hold" in err[0]
