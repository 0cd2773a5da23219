"""String stability of the paper's law with actuator lag and delay, on the engine's step scheme.

The follower's linear (unsaturated) loop, exact for the step scheme (constant acceleration over a
step, so v = q x and a = q (z - 1) / dt x with q = 2 (z - 1) / (dt (z + 1)); the drivetrain of
`platoon.model.actuation`: a_k = beta a_{k-1} + alpha u_{k-D}; eq 13: u = (lambda e + dv) / h):

    G(z) = X_n / X_{n-1}
         = alpha z^-D (lambda + q) / (h r (1 - beta / z) + alpha z^-D (lambda + q (1 + lambda h)))

with r = q (z - 1) / dt. The platoon is string stable when the loop is stable and
sup over 0 < w < pi / dt of |G(e^{i w dt})| <= 1. Continuous time with lag only gives h >= 2 tau
(models.md s5); this is the exact bound for the discretisation the engine runs, delay included.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from platoon.model.actuation import Actuation
from platoon.model.params import Model

#: Frequencies at which |G| is evaluated, per decade of the band (0, pi / dt).
_SAMPLES = 4000


def peak_gain(time_gap_s: float, gain_per_s: float, actuation: Actuation, step_s: float) -> float:
    """sup |G| over the band, or inf if the follower's own loop is unstable."""
    alpha, d = actuation.alpha(step_s), actuation.delay_steps(step_s)
    beta, h, lam, dt = 1.0 - alpha, time_gap_s, gain_per_s, step_s
    # Stability: the characteristic polynomial (denominator times z^(D+2) (z + 1) dt^2 / 2).
    # Build it from polynomials in z: q = 2 (z - 1) / (dt (z + 1)), r = q (z - 1) / dt.
    z1 = np.poly1d([1.0, -1.0])  # z - 1
    zp = np.poly1d([1.0, 1.0])  # z + 1
    zd = np.poly1d([1.0] + [0.0] * d)  # z^D
    # h r (1 - beta/z) z^(D+1) (z+1) dt^2 / 2 = h (z-1)^2 (z - beta) z^D
    lhs = h * z1 * z1 * np.poly1d([1.0, -beta]) * zd
    # alpha (lambda + q (1 + lambda h)) z (z+1) dt^2 / 2
    rhs = alpha * np.poly1d([1.0, 0.0]) * (lam * zp * dt * dt / 2 + (1 + lam * h) * z1 * dt)
    roots = (lhs + rhs).roots
    if roots.size and np.max(np.abs(roots)) >= 1.0 - 1e-12:
        return math.inf
    w = np.geomspace(1e-4, 1.0, _SAMPLES) * math.pi / dt * (1 - 1e-9)
    z = np.exp(1j * w * dt)
    q = 2.0 * (z - 1.0) / (dt * (z + 1.0))
    r = q * (z - 1.0) / dt
    zmd = z ** (-d)
    den = h * r * (1.0 - beta / z) + alpha * zmd * (lam + q * (1 + lam * h))
    g = alpha * zmd * (lam + q) / den
    return float(np.max(np.abs(g)))


def stable_time_gap_s(
    gain_per_s: float, actuation: Actuation, step_s: float, at_least_s: float = 0.0
) -> float:
    """The smallest time gap >= `at_least_s` that is string stable (to 1 ms), by bisection."""
    if peak_gain(at_least_s, gain_per_s, actuation, step_s) <= 1.0 + 1e-9 and at_least_s > 0:
        return at_least_s
    lo, hi = max(at_least_s, 1e-3), max(at_least_s, 0.1) + 1.0
    while peak_gain(hi, gain_per_s, actuation, step_s) > 1.0 + 1e-9:
        lo, hi = hi, 2.0 * hi
        if hi > 60.0:
            raise ValueError("no string-stable time gap below 60 s")
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        if peak_gain(mid, gain_per_s, actuation, step_s) <= 1.0 + 1e-9:
            hi = mid
        else:
            lo = mid
    return hi


@functools.lru_cache(maxsize=256)  # a model is a frozen value; the bound costs a bisection
def stabilised(model: Model) -> tuple[Model, str | None]:
    """`model` with its controller's time gap raised to the string-stable bound of its
    drivetrain (models.md s5) if it is below it, and why; unchanged (None) otherwise. The
    ideal vehicle keeps its gap (h >= dt is checked where scenarios are read)."""
    actuation = model.vehicle.actuation
    if actuation.ideal:
        return model, None
    ctrl = model.controller
    if peak_gain(ctrl.time_gap_s, ctrl.gain_per_s, actuation, model.step_s) <= 1.0 + 1e-9:
        return model, None
    h = stable_time_gap_s(ctrl.gain_per_s, actuation, model.step_s, ctrl.time_gap_s)
    why = (
        f"time gap raised from {ctrl.time_gap_s:.2f} s to {h:.3f} s: string stability with "
        f"actuator lag {actuation.lag_s:g} s and delay {actuation.delay_s:g} s "
        f"(lambda {ctrl.gain_per_s:g} 1/s, step {model.step_s:g} s)"
    )
    return replace(model, controller=replace(ctrl, time_gap_s=h)), why
