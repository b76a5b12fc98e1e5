"""Deep reinforcement learning around the NMPC: environment, reward, action maps, training, evaluation.

``from twin_core.rl import TwinEnv, EnvConfig`` is the environment of the paper's method; see
:mod:`twin_core.rl.env`.
"""

from twin_core.rl.env import DriftConfig, EnvConfig, TwinEnv, draw_scenario

__all__ = ["DriftConfig", "EnvConfig", "TwinEnv", "draw_scenario"]
