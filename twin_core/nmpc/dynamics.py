"""The NMPC's prediction model on CasADi symbols: the hull of :mod:`twin_core.vessel` in the
environment of :mod:`twin_core.environment` (eq. 10a), with the same equations as the simulator,
the what-if replay and the twin's prediction (:class:`twin_core.environment.EnvironmentBatch`).

At every RK4 stage, from the stage state:

- the current over ground (NED, where it flows TO) in body axes, ``nu_c = R(psi)^T v_c``, is what
  the hull's damping sees: ``nu_r = nu - nu_c`` (:func:`twin_core.vessel.body_force_terms`);
- the air velocity relative to the hull, ``a = R(psi)^T v_w - (u, v)`` with ``v_w`` the true wind's
  velocity over ground (NED, where the air goes TO), gives the wind force (its share beyond the
  still-air drag of the own motion, :meth:`twin_core.environment.WindCoefficients.wind_force`),
  added to the body force ``d``;
- the mean wave drift at the stage's heading (:func:`twin_core.environment.wave_drift_force`), too.

The air speed is ``sqrt(a_u^2 + a_v^2 + AIR_SPEED_EPS)``: the force is smooth (``a_u |a|`` is C1
but the derivative of ``sqrt`` at 0 is not finite, and CasADi would evaluate ``0 * inf``), which
matters where the air is still relative to the hull: a vessel at rest in a measured calm, or one
that drifts with the wind; elsewhere it changes the speed by ``AIR_SPEED_EPS / (2 |a|)`` (5e-7 m/s
at 1 m/s). With no wind known the coefficients are zero, so the force is exactly zero.
"""

from __future__ import annotations

from typing import Any

from twin_core.environment import WindCoefficients, current_body, wave_drift_force
from twin_core.vessel import N_PARAMS, state_derivative_terms

#: (m/s)^2 under the square root of the air speed (see the module's docstring)
AIR_SPEED_EPS = 1e-6
#: NLP parameters of the environment: current (north, east) m/s TO; true wind velocity over ground
#: (north, east) m/s TO; wind coefficients (c_x, c_y, c_n) and their areas and length; the mean wave
#: drift's six heading harmonics (:func:`twin_core.environment.wave_drift_force`)
ENVIRONMENT_SIZES = {"current": 2, "wind": 2, "wind_coefficients": 6, "wave_drift": 6}


def casadi_environment_derivative(
    x: Any, tau: Any, d: Any, p: Any, env: dict[str, Any], air_speed_eps: float = AIR_SPEED_EPS
) -> Any:
    """x_dot as a CasADi column for symbols x (6), tau (2), d (3), p (14) and the environment's
    parameters ``env`` (:data:`ENVIRONMENT_SIZES`); ``air_speed_eps`` 0: the exact air speed (for
    evaluation only, as the numpy replays have it: its derivative at still air is not finite)."""
    import casadi as ca

    state = [x[i] for i in range(6)]
    psi, u, v = state[2], state[3], state[4]
    # every sine and cosine of the model is of psi: one node each
    s_psi, c_psi = ca.sin(psi), ca.cos(psi)

    def sin(_: Any) -> Any:
        return s_psi

    def cos(_: Any) -> Any:
        return c_psi

    current, wind, coef = env["current"], env["wind"], env["wind_coefficients"]
    nu_c = current_body((current[0], current[1]), psi, sin, cos)
    w_u, w_v = current_body((wind[0], wind[1]), psi, sin, cos)
    hull = WindCoefficients(coef[0], coef[1], coef[2], coef[3], coef[4], coef[5])
    wind_force = hull.wind_force(w_u - u, w_v - v, u, v, lambda s: ca.sqrt(s + air_speed_eps))
    drift = wave_drift_force([env["wave_drift"][i] for i in range(6)], psi, sin, cos)
    terms = state_derivative_terms(
        state,
        tau[0],
        tau[1],
        [d[i] + wind_force[i] + drift[i] for i in range(3)],
        [p[i] for i in range(N_PARAMS)],
        sin,
        cos,
        nu_c,
    )
    return ca.vertcat(*terms)


def casadi_environment_rk4(
    x: Any,
    tau: Any,
    d: Any,
    p: Any,
    env: dict[str, Any],
    dt_s: Any,
    substeps: int,
    air_speed_eps: float = AIR_SPEED_EPS,
) -> Any:
    """One RK4 step (CasADi) of the model in the environment, the environment held over the step
    (``dt_s`` a number or a symbol)."""
    h = dt_s / substeps
    for _ in range(substeps):
        k1 = casadi_environment_derivative(x, tau, d, p, env, air_speed_eps)
        k2 = casadi_environment_derivative(x + 0.5 * h * k1, tau, d, p, env, air_speed_eps)
        k3 = casadi_environment_derivative(x + 0.5 * h * k2, tau, d, p, env, air_speed_eps)
        k4 = casadi_environment_derivative(x + h * k3, tau, d, p, env, air_speed_eps)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
