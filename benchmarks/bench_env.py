"""Steps/s of graff/Grasp-v0 against raw MuJoCo and gymnasium-robotics' Adroit env.

    MUJOCO_GL=egl python benchmarks/bench_env.py [--steps 3000] [--json]

Same as ``graff bench --only env`` (the code lives in :mod:`graff.bench`).
"""

import sys

from graff.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "--only", "env", *sys.argv[1:]]))
