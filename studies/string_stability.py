"""`platoon stability`: the string-stability suite (issue 9 point 4), the Plexe scenarios on the
project's own motion planner and drivetrain.

    platoon stability [--out docs] [--quick]

A platoon of N followers behind a leader (vehicle 0), at equilibrium (spacing s_j + h v0, v0 =
25 m/s), under (a) a sinusoidal leader speed 25 +- 2 m/s with a 10 s period and (b) an emergency
brake of the leader at the vehicle's a_min to a stop; steps 0.1 and 0.01 s, actuator lags 0 to
0.5 s. Each case runs with the enforcement of `platoon.behaviour.stability.stabilised` (the time
gap raised to the string-stable bound) and without it (h = 0.6 s). Writes
`OUT/string_stability.md` and `OUT/figures/stability_*.png`, prints a summary, and exits 1 if a
case the enforcement admits amplifies (> 1 + `TOLERANCE`: vehicle by vehicle for the sinusoid,
along the platoon for the saturated brake, `Result.passed`) or collides.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoon.behaviour.planner import FleetPlanner, integrate
from platoon.behaviour.stability import peak_gain, stabilised
from platoon.errors import UsageError
from platoon.model.params import Controller, Model, Road, Vehicle

SPEED_MPS = 25.0  #: v0, the equilibrium speed
SINE_AMPLITUDE_MPS = 2.0  #: leader speed 25 +- 2 m/s ...
SINE_PERIOD_S = 10.0  #: ... with a 10 s period (the issue's test)
SINE_DURATION_S = 120.0  #: simulated; amplitudes are measured over the second half
BRAKE_MAX_S = 60.0  #: the brake runs until every vehicle has stopped, at most this long
SPEED_CAP_MPS = 60.0  #: far above v0: the cap never binds
TIME_GAP_S, GAIN_PER_S = 0.6, 0.5  #: the paper's h and lambda
TOLERANCE = 1e-3  #: per-vehicle amplification passes at <= 1 + TOLERANCE (numerics)
SIZES, QUICK_SIZES = (10, 22), (10,)
STEPS_S, QUICK_STEPS_S = (0.1, 0.01), (0.1,)
LAGS_S, QUICK_LAGS_S = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5), (0.0, 0.5)
SCENARIOS = ("sinusoid", "brake")
LENGTH_M = Vehicle().length_m
JAM_SPACING_M = Road().jam_spacing_m


@dataclass(frozen=True)
class Case:
    """One run: scenario, followers, step, lag, and whether the enforcement applies."""

    scenario: str
    n: int
    step_s: float
    lag_s: float
    enforced: bool

    def model(self) -> tuple[Model, str | None]:
        """The vehicle type of the run, and why its time gap was raised (None: it was not)."""
        throttle = 1.0 if self.scenario == "sinusoid" else Vehicle().throttle
        model = Model(
            step_s=self.step_s,
            vehicle=Vehicle(throttle=throttle, actuator_lag_s=self.lag_s, actuator_delay_s=0.0),
            controller=Controller(time_gap_s=TIME_GAP_S, gain_per_s=GAIN_PER_S),
        )
        return stabilised(model) if self.enforced else (model, None)


@dataclass(frozen=True)
class Result:
    """What one run measured, vehicle by vehicle (index 0: the leader)."""

    case: Case
    time_gap_s: float
    why: str | None
    predicted_peak: float  #: sup |G| of the exact discrete loop at this h (platoon.behaviour)
    error_amplitude_m: np.ndarray  #: followers 1..N: steady (sinusoid) or peak (brake) |e|
    speed_amplitude_mps: np.ndarray  #: vehicles 0..N: steady speed amplitude / peak closing speed
    min_gap_m: np.ndarray  #: pairs (n-1, n), n = 1..N: smallest bumper gap over the run
    simulated_s: float

    @property
    def error_ratio(self) -> np.ndarray:
        """|e_n| / |e_{n-1}|, n = 2..N."""
        return self.error_amplitude_m[1:] / self.error_amplitude_m[:-1]

    @property
    def speed_ratio(self) -> np.ndarray:
        """Speed amplitude of vehicle n over that of n - 1 (sinusoid, n = 1..N) or peak closing
        speed of pair n over pair n - 1 (brake, n = 2..N)."""
        s = self.speed_amplitude_mps if self.case.scenario == "sinusoid" else self.closing
        return s[1:] / s[:-1]

    @property
    def closing(self) -> np.ndarray:
        """Brake: the peak closing speed of each pair (n-1, n), n = 1..N."""
        return self.speed_amplitude_mps[1:]

    @property
    def growth(self) -> float:
        """max_n |e_n| / |e_1|: the platoon-wide (l-infinity) growth of the spacing error."""
        return float(self.error_amplitude_m.max() / self.error_amplitude_m[0])

    @property
    def worst(self) -> float:
        """The largest per-vehicle amplification, spacing error or speed."""
        return float(max(self.error_ratio.max(), self.speed_ratio.max()))

    @property
    def collisions(self) -> int:
        return int(np.count_nonzero(self.min_gap_m <= 0.0))

    @property
    def passed(self) -> bool:
        """The sinusoid (the linear loop the bound is about): per-vehicle amplification <= 1.
        The brake (every vehicle at a_min, the guard binding: not that loop): no error grows
        beyond the first follower's (max |e_n| / |e_1| <= 1). Both: no collision."""
        amplified = self.worst if self.case.scenario == "sinusoid" else self.growth
        return amplified <= 1.0 + TOLERANCE and self.collisions == 0


def run(case: Case) -> Result:
    """Drive the platoon with `FleetPlanner.accel` -> `.actuate` -> `integrate` (the pattern of
    tests/test_actuation.py::brake_test and tests/test_platoon.py::sinusoid_amplitudes)."""
    model, why = case.model()
    planner = FleetPlanner([model])
    dt, h, n = model.step_s, model.controller.time_gap_s, case.n
    predicted = peak_gain(h, GAIN_PER_S, model.vehicle.actuation, dt)
    delay = planner.max_delay_steps
    total = n + 1  # the leader and N followers
    x = -np.arange(total) * (JAM_SPACING_M + h * SPEED_MPS)
    v = np.full(total, SPEED_MPS)
    act, pending = np.zeros(total), np.zeros((total, delay))
    min_gap = np.full(n, np.inf)
    errors, speeds = [], []
    if case.scenario == "sinusoid":  # the leader's speed is prescribed, the followers planned
        group, controlled = np.zeros(n, np.int64), np.ones(n, bool)
        cap, omega = np.full(n, SPEED_CAP_MPS), 2.0 * math.pi / SINE_PERIOD_S
        steps = round(SINE_DURATION_S / dt)
        for k in range(steps):
            t = k * dt
            spacing, ahead_v, ahead_a = x[:-1] - x[1:], v[:-1], act[:-1]
            plan = planner.accel(
                group, v[1:], spacing, ahead_v, ahead_a, controlled, cap, None,
                act[1:], pending[1:],
            )  # fmt: skip
            errors.append(plan.spacing_error_m)
            lead_a = SINE_AMPLITUDE_MPS * omega * math.cos(omega * (t + dt / 2))  # step mean
            realised = planner.actuate(group, plan.accel_mps2, act[1:], pending[1:])
            x_f, v_f, _ = integrate(x[1:], v[1:], realised, dt)
            x[0] += v[0] * dt + 0.5 * lead_a * dt * dt
            v[0] = SPEED_MPS + SINE_AMPLITUDE_MPS * math.sin(omega * (t + dt))
            act[0], act[1:] = lead_a, realised
            x[1:], v[1:] = x_f, v_f
            speeds.append(v.copy())
            np.minimum(min_gap, x[:-1] - LENGTH_M - x[1:], out=min_gap)
        e, s = np.array(errors)[steps // 2 :], np.array(speeds)[steps // 2 :]
        error_amp = (e.max(axis=0) - e.min(axis=0)) / 2
        speed_amp = (s.max(axis=0) - s.min(axis=0)) / 2
    else:  # the leader brakes at a_min to a stop (hold speed 0), everyone planned
        group, controlled = np.zeros(total, np.int64), np.arange(total) > 0
        cap = np.full(total, SPEED_CAP_MPS)
        hold = np.concatenate(([0.0], np.full(n, np.inf)))
        error_amp, closing = np.zeros(n), np.zeros(n)
        steps = 0
        while steps < round(BRAKE_MAX_S / dt) and (steps < 2 or np.any(v > 0.0)):
            spacing = np.concatenate(([1e9], x[:-1] - x[1:]))
            ahead_v = np.concatenate(([v[0]], v[:-1]))
            ahead_a = np.concatenate(([0.0], act[:-1]))
            plan = planner.accel(group, v, spacing, ahead_v, ahead_a, controlled, cap, hold,
                                 act, pending)  # fmt: skip
            np.maximum(error_amp, np.abs(plan.spacing_error_m[1:]), out=error_amp)
            act = planner.actuate(group, plan.accel_mps2, act, pending)
            x, v, _ = integrate(x, v, act, dt)
            np.maximum(closing, v[1:] - v[:-1], out=closing)
            np.minimum(min_gap, x[:-1] - LENGTH_M - x[1:], out=min_gap)
            steps += 1
        speed_amp = np.concatenate(([SPEED_MPS], closing))
    return Result(case, h, why, predicted, error_amp, speed_amp, min_gap, steps * dt)


def cases(quick: bool) -> list[Case]:
    """Every case of the full suite, or of the quick profile (N = 10, dt = 0.1 s, tau 0, 0.5)."""
    sizes, steps, lags = (QUICK_SIZES, QUICK_STEPS_S, QUICK_LAGS_S) if quick else (
        SIZES, STEPS_S, LAGS_S)  # fmt: skip
    return [
        Case(sc, n, dt, tau, enforced)
        for sc in SCENARIOS
        for n in sizes
        for dt in steps
        for tau in lags
        for enforced in (True, False)
    ]


def run_all(todo: Sequence[Case], workers: int) -> list[Result]:
    """The runs, in `todo`'s order, on `workers` processes (1: in this one)."""
    if workers <= 1:
        return [run(c) for c in todo]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run, todo, chunksize=1))


def main(argv: Sequence[str] | None = None, prog: str = "platoon stability") -> int:
    """Run the suite, write the document and its figures; exit 1 if an enforced case fails."""
    from studies.string_stability_doc import write_document
    from tools.cli import ArgumentParser, check_out_dir, whole

    parser = ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs", help="folder of string_stability.md and "
                        "figures/ (default docs)")  # fmt: skip
    parser.add_argument("--quick", action="store_true", help="reduced set: N = 10, dt = 0.1 s, "
                        "tau 0 and 0.5 s (for the test)")  # fmt: skip
    parser.add_argument("--workers", type=whole(1, 64), default=min(os.cpu_count() or 1, 4),
                        help="processes (default: the cores, at most 4)")  # fmt: skip
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    out = check_out_dir(args.out)
    started = time.monotonic()
    results = run_all(cases(args.quick), args.workers)
    wall_s = time.monotonic() - started
    try:
        doc = write_document(results, out, args.quick, wall_s)
    except OSError as exc:
        raise UsageError(f"--out {out}: {exc.strerror or exc}") from None
    print(summary(results, wall_s, doc))
    return 0 if all(r.passed for r in results if r.case.enforced) else 1


def summary(results: Iterable[Result], wall_s: float, doc: Path) -> str:
    """The lines printed at the end: the enforced cases' worst figures and the verdict."""
    results = list(results)
    enforced = [r for r in results if r.case.enforced]
    worst = max(enforced, key=lambda r: r.worst)
    tight = min(enforced, key=lambda r: float(r.min_gap_m.min()))
    failed = [r for r in enforced if not r.passed]

    def name(r: Result) -> str:
        c = r.case
        return f"{c.scenario} N={c.n} dt={c.step_s:g} tau={c.lag_s:g}"

    lines = [
        f"string stability: {len(results)} runs in {wall_s:.0f} s -> {doc}",
        f"enforced: worst per-vehicle amplification {worst.worst:.4f} ({name(worst)}), "
        f"smallest gap {float(tight.min_gap_m.min()):.2f} m ({name(tight)})",
        f"enforced: {len(enforced) - len(failed)}/{len(enforced)} pass"
        + ("" if not failed else "; FAILED: " + ", ".join(name(r) for r in failed)),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    from tools.cli import usage_errors

    sys.exit(usage_errors(main)())
