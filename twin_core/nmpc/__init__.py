"""The NMPC of eq. (10): direct multiple shooting, RK4, APF obstacle costs, CasADi.

The solver is built once per :class:`NMPCConfig` and cached (per process, and, for the
JIT-compiled variant, on disk). Everything that changes at run time is an NLP parameter:
the weights Q, R, W, all 14 model parameters, the disturbance estimate d (eq. 10e), the
environment (current over ground, true wind velocity, wind coefficients and areas:
:meth:`NMPC.set_environment`, the equations in :mod:`twin_core.nmpc.dynamics`), the
references psi_des/u_des per stage, and the obstacle slots. Changing any of them never
rebuilds or recompiles the solver. A calm environment (no current, no wind known, the default)
is the model plus d alone.

Decision variables per stage k: the state X_k (6) and the *normalised* input U_k = tau_k / tau_scale
(2; tau_scale = the largest admissible |tau_u|, |tau_r|), so that R weighs inputs of order one.
Q and W weigh the state error of eq. (9) in SI units (rad, m/s, rad/s).

Slack variables (10f, 10g): with ``slack_formulation="explicit"`` the OCP carries xi_k with
``-xi_k <= x~_k <= xi_k`` and ``xi_k >= 0`` literally. With W >= 0 the inner minimum over xi is
attained at xi = |x~| (elementwise), so the slack term equals ``x~' W x~`` exactly; the default
``"eliminated"`` formulation uses that closed form, which gives the same optimum with fewer
variables and without the sign-switching inequalities that make the active-set QP slow.
Both report xi = |x~| as the slack trajectory. (Only the psi, u and r rows of eq. (9) are not
identically zero, so only those slacks exist; W[0], W[1], W[4] multiply zero.)

A failed solve of the exact-Hessian SQP is retried in the same call by the Gauss-Newton SQP of the
same OCP, from the same warm start (``NMPCConfig.retry``, default on; ``"off"`` is the paper's
configuration). Some weights make the Lagrangian's Hessian indefinite enough that the SQP's
eigen-clip convexification fails and the solver stops at its first step without a QP; the
Gauss-Newton Hessian (2 J' diag(weights) J of the cost's residuals) needs no convexification.
"""

from twin_core.nmpc.config import (
    ERROR_ROWS,
    NMPC_RETRIES,
    NMPC_SOLVERS,
    TAU_SCALE,
    NMPCConfig,
    NMPCRetry,
    NMPCSolution,
    NMPCSolver,
    NMPCWeights,
)
from twin_core.nmpc.controller import NMPC
from twin_core.nmpc.ocp import get_shift, get_solver, shift_cache_path, solver_cache_path

__all__ = [
    "ERROR_ROWS",
    "NMPC",
    "NMPC_RETRIES",
    "NMPC_SOLVERS",
    "TAU_SCALE",
    "NMPCConfig",
    "NMPCRetry",
    "NMPCSolution",
    "NMPCSolver",
    "NMPCWeights",
    "get_shift",
    "get_solver",
    "shift_cache_path",
    "solver_cache_path",
]
