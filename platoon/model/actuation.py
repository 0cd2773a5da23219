"""The drivetrain between a command and the acceleration it gets: a pure delay and a first-order
lag, and the lag-free "virtual vehicle" that the no-collision guard reasons about.

Discrete model, exact for the engine's step dt (zero-order hold): a command u_k issued at step k
reaches the actuator D = round(d / dt) steps later, and the acceleration realised over step k is

    a_k = beta a_{k-1} + alpha u_{k-D},   alpha = 1 - exp(-dt / tau),  beta = 1 - alpha,

(tau = 0: alpha = 1, a_k = u_{k-D}; with d = 0 too, a_k = u_k, the ideal vehicle of the paper).

The virtual vehicle. With tau_d = beta dt / alpha (the discrete time constant) define
w_k = v_k + tau_d (a_{k-1} + B), B = -a_min. Then, while the vehicle moves,
    w_{k+1} = v_k + a_k dt + tau_d (a_k + B) = v_k + (dt / alpha) a_k + tau_d B
            = v_k + tau_d a_{k-1} + u_{k-D} dt + tau_d B = w_k + u_{k-D} dt,
because dt + tau_d = dt / alpha and (dt / alpha) alpha = dt. So w is a lag-free vehicle driven
directly by the delayed commands. Since every command is >= -B, a_{k-1} >= -B and v <= w: the real
vehicle is never faster than the virtual one, so it never travels farther, and it has stopped
once the virtual one has (integrate stops exactly at v = 0; a real vehicle that stops mid-step
travels less than the trapezoid of the step). Hence: if the virtual vehicle, after the D
commands already in the pipeline and then braking at -B, stops s_j behind where the vehicle
ahead stops braking at -B from now, so does the real one. That is the guard's invariant with
(x, v) replaced by the virtual state after the pipeline (`virtual_state`); braking fully keeps
the virtual trajectory (and so the invariant) from one step to the next, as in the ideal case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Actuation:
    """A vehicle class's drivetrain: first-order lag and pure delay (0, 0: the ideal vehicle)."""

    lag_s: float = 0.0  #: tau, time constant of the first-order lag, s
    delay_s: float = 0.0  #: d, pure delay between command and actuator, s

    @property
    def ideal(self) -> bool:
        """No lag and no delay: the command is the acceleration."""
        return self.lag_s == 0.0 and self.delay_s == 0.0

    def alpha(self, step_s: float) -> float:
        """alpha = 1 - exp(-dt / tau), the share of a command realised within one step."""
        return 1.0 if self.lag_s <= 0.0 else -math.expm1(-step_s / self.lag_s)

    def delay_steps(self, step_s: float) -> int:
        """D = round(d / dt), the steps a command waits before it reaches the actuator."""
        return round(self.delay_s / step_s)

    def time_constant_s(self, step_s: float) -> float:
        """tau_d = (1 - alpha) dt / alpha, the discrete lag's time constant (0 without lag)."""
        a = self.alpha(step_s)
        return (1.0 - a) * step_s / a


def realise(
    actuator_mps2: FloatArray, command_mps2: FloatArray, alpha: float | FloatArray
) -> FloatArray:
    """a_k = (1 - alpha) a_{k-1} + alpha u: the acceleration realised over this step from the
    previous one and the command reaching the actuator now."""
    if isinstance(alpha, float) and alpha == 1.0:
        return command_mps2
    return actuator_mps2 + alpha * (command_mps2 - actuator_mps2)


def virtual_state(
    speed_mps: FloatArray,
    actuator_mps2: FloatArray,
    pending_mps2: FloatArray,
    time_constant_s: float | FloatArray,
    brake_mps2: float,
    step_s: float,
) -> tuple[FloatArray, FloatArray]:
    """The virtual vehicle (see the module docstring) once the commands already in the pipeline
    have acted: its speed w_{k+D} and how far it has gone meanwhile, m.

    `pending_mps2` is (vehicles, D), oldest first (D = 0: an empty second axis); the virtual
    vehicle moves by the step scheme and does not reverse (w >= 0, as `integrate`).
    """
    w = speed_mps + time_constant_s * (actuator_mps2 + brake_mps2)
    advance = np.zeros_like(w)
    for j in range(pending_mps2.shape[1]):
        w_next = np.maximum(w + pending_mps2[:, j] * step_s, 0.0)
        advance = advance + 0.5 * (w + w_next) * step_s
        w = w_next
    return w, advance
