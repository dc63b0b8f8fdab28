"""Env steps/s during PPO training against the env's own steps/s with the same workers.

    MUJOCO_GL=egl python benchmarks/bench_training.py [--preset cpu] [--json]

Same as ``graff bench --only training`` (the code lives in :mod:`graff.bench`).
"""

import sys

from graff.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "--only", "training", *sys.argv[1:]]))
