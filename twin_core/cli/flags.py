"""The flags and argument helpers that several ``asv-twin`` commands share: ``--jit``,
``--nmpc-retry``/``--nmpc-solver``, ``--disturbances``, ``--ray`` (and its address check), the
identification choices, and the env that ``train`` and ``bench train`` build from their flags.
No command of its own."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:  # (imported where used: ``asv-twin --help`` loads no solver and no torch)
    from twin_core.rl.env import EnvConfig, Identification


#: twin_core.rl.env.IDENTIFICATIONS (not imported: ``asv-twin --help`` loads no solver)
IDENTIFICATION_CHOICES = ("none", "off-centre", "truth-centred", "drift")

DISTURBANCE_PRESETS = ("off", "light", "heavy")


def jit_flag(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--jit",
        dest="jit",
        action="store_true",
        default=None,
        help="JIT-compile the solver (default when gcc is present)",
    )
    group.add_argument("--no-jit", dest="jit", action="store_false", help="do not JIT-compile the solver")


def nmpc_retry_flag(parser: argparse.ArgumentParser, solver_flag: bool = True) -> None:
    """``--nmpc-retry`` and (``solver_flag``: simulate names its solver with ``--solver``)
    ``--nmpc-solver``."""
    from twin_core.nmpc.config import NMPC_RETRIES, NMPC_SOLVERS

    parser.add_argument(
        "--nmpc-retry",
        choices=NMPC_RETRIES,
        default="gauss-newton",
        help="a failed exact-Hessian SQP solve is solved again by the Gauss-Newton SQP (default); off: the "
        "paper's NMPC, where such a solve falls back on the previous plan",
    )
    if solver_flag:
        parser.add_argument(
            "--nmpc-solver",
            choices=NMPC_SOLVERS,
            default="sqp",
            help="the NMPC's solver: the SQP iterated to convergence (default) or the real-time iteration",
        )


def disturbances_arg(p: argparse.ArgumentParser, default: str | None, help_text: str | None = None) -> None:
    p.add_argument("--disturbances", choices=DISTURBANCE_PRESETS, default=default, help=help_text)


def ray_flag(
    p: argparse.ArgumentParser,
    what: str = "run the env workers as Ray actors (one CPU each) on the cluster at ADDRESS (HOST:PORT, "
    "what `ray start --head` printed); --ray alone starts a local Ray",
) -> None:
    """``--ray [ADDRESS]`` (``train``, ``bench train``, ``evaluate``): ``local`` when given alone."""
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help=what)


def ray_address_refused(args: argparse.Namespace) -> bool:
    """Is ``--ray``'s address one where nothing listens (said on stderr)? Checked before any work:
    ``ray.init`` retries such an address for minutes."""
    from twin_core.ray_cluster import check_address

    try:
        if args.ray is not None:
            check_address(args.ray)
    except ValueError as exc:
        print(f"error: --ray: {exc}", file=sys.stderr)
        return True
    return False


def env_config_from_args(args: argparse.Namespace) -> EnvConfig:
    """The env of ``train`` and ``bench train``; a mode that sets the model defaults to the drift
    setting with the residual observation."""
    from twin_core.rl.env import EnvConfig
    from twin_core.rl.reward import RewardConfig

    identification = cast(
        "Identification", getattr(args, "identification", None) or ("drift" if args.mode != "weights" else "none")
    )
    residual = getattr(args, "residual_observation", None)
    residual = residual if residual is not None else args.mode != "weights"
    from twin_core.rl.actions import WeightBounds
    from twin_core.rl.tunings import tuning

    centre = getattr(args, "weights_centre", None)
    bounds = WeightBounds.centred_on(tuning(centre)) if centre is not None else WeightBounds()
    return EnvConfig(
        mode=args.mode,
        disturbances=args.disturbances,
        identification=identification,
        residual_observation=residual,
        alpha=getattr(args, "alpha", 0.25),
        reward=RewardConfig(fidelity_weight=getattr(args, "fidelity_weight", 0.0)),
        jit=args.jit,
        weight_bounds=bounds,
        nmpc_retry=args.nmpc_retry,
        nmpc_solver=getattr(args, "nmpc_solver", "sqp"),
    )
