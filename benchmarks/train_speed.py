"""Training speed with the NMPC in the loop (same as `asv-twin bench train`): env steps/s of one env
alone and of PPO over SubprocVecEnv workers (or Ray actors with --ray [ADDRESS]), gradient updates
included. benchmarks/ray_training.py sets the two side by side over several K.

    .venv/bin/python benchmarks/train_speed.py [--mode weights|model|both] [--disturbances light] [--envs 2] [--ray]
"""

from __future__ import annotations

import sys

from twin_core.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "train", *sys.argv[1:]]))
