"""The ``graff`` entry point as a shell sees it."""

from __future__ import annotations

import subprocess
import sys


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
