"""The string-stability suite's document and figures (`platoon stability`,
`studies.string_stability`): `OUT/string_stability.md` and `OUT/figures/stability_*.png`
(matplotlib, Agg backend)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from studies.string_stability import (
    BRAKE_MAX_S,
    GAIN_PER_S,
    SINE_AMPLITUDE_MPS,
    SINE_DURATION_S,
    SINE_PERIOD_S,
    SPEED_MPS,
    TIME_GAP_S,
    TOLERANCE,
    Result,
)

FIGURES = ("stability_amplification.png", "stability_min_gap.png")
_TITLES = {
    "sinusoid": f"Sinusoidal leader: {SPEED_MPS:g} +- {SINE_AMPLITUDE_MPS:g} m/s, "
    f"period {SINE_PERIOD_S:g} s",
    "brake": f"Emergency brake: the leader at a_min from {SPEED_MPS:g} m/s to a stop",
}


def _key(r: Result) -> tuple[int, float, float]:
    return r.case.n, r.case.step_s, r.case.lag_s


def _table(results: Sequence[Result], scenario: str) -> list[str]:
    pairs: dict[tuple[int, float, float], dict[bool, Result]] = {}
    for r in results:
        if r.case.scenario == scenario:
            pairs.setdefault(_key(r), {})[r.case.enforced] = r
    speed = "speed" if scenario == "sinusoid" else "closing speed"
    lines = [
        "| N | dt (s) | tau (s) | h used (s) | sup\\|G\\| | e ratio | max e / e1 | "
        f"{speed} ratio | "
        "min gap (m) | pass | h = 0.6: sup\\|G\\| | e ratio | "
        f"{speed} ratio | min gap (m) | collisions |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|---:|---:|---:|---:|---:|",
    ]
    for key in sorted(pairs):
        on, off = pairs[key][True], pairs[key][False]
        n, dt, tau = key
        lines.append(
            f"| {n} | {dt:g} | {tau:g} | {on.time_gap_s:.3f} | {on.predicted_peak:.4f} | "
            f"{on.error_ratio.max():.4f} | {on.growth:.4f} | {on.speed_ratio.max():.4f} | "
            f"{on.min_gap_m.min():.2f} | {'pass' if on.passed else '**FAIL**'} | "
            f"{off.predicted_peak:.4f} | {off.error_ratio.max():.4f} | "
            f"{off.speed_ratio.max():.4f} | {off.min_gap_m.min():.2f} | {off.collisions} |"
        )
    return lines


def _cumulative(results: Sequence[Result]) -> list[str]:
    """The issue's measure: speed amplitude of vehicle 10 over vehicle 1, sinusoid, N = 10."""
    lines = [
        "| dt (s) | tau (s) | h = 0.6 s: V10 / V1 | enforced: h (s) | V10 / V1 |",
        "|---:|---:|---:|---:|---:|",
    ]
    rows: dict[tuple[float, float], dict[bool, Result]] = {}
    for r in results:
        if r.case.scenario == "sinusoid" and r.case.n == 10:
            rows.setdefault((r.case.step_s, r.case.lag_s), {})[r.case.enforced] = r
    for (dt, tau), pair in sorted(rows.items()):
        on, off = pair[True], pair[False]
        ratio = [float(p.speed_amplitude_mps[10] / p.speed_amplitude_mps[1]) for p in (off, on)]
        lines.append(f"| {dt:g} | {tau:g} | {ratio[0]:.3f} | {on.time_gap_s:.3f} | "
                     f"{ratio[1]:.3f} |")  # fmt: skip
    return lines


def _failures(enforced: Sequence[Result]) -> list[str]:
    """What the failing enforced cases have in common, stated from the numbers."""
    failed = [r for r in enforced if not r.passed]
    if not failed:
        return []
    lines = ["Failing enforced cases:", ""]
    for r in failed:
        c = r.case
        lines.append(
            f"- {c.scenario}, N {c.n}, dt {c.step_s:g} s, tau {c.lag_s:g} s (h {r.time_gap_s:.3f} "
            f"s): spacing-error ratio {r.error_ratio.max():.4f} at vehicle "
            f"{int(r.error_ratio.argmax()) + 2}, speed ratio {r.speed_ratio.max():.4f}, "
            f"max_n |e_n| / |e_1| = {r.growth:.4f}, collisions {r.collisions}"
        )
    if all(r.case.scenario == "brake" for r in failed):
        bounded = all(r.growth <= 1.0 + TOLERANCE for r in failed)
        lines += [
            "",
            "Every failure is in the emergency brake, which is not the linear loop the bound is "
            "derived for: every vehicle brakes at a_min (eq 9's floor) and the guard binds, so "
            "the peak errors need not fall vehicle by vehicle. "
            + (
                "In each failing case the largest error of the platoon is still the first "
                "follower's (max e / e1 <= 1): local bumps, no growth along the string."
                if bounded
                else "In some failing case the error grows along the string (max e / e1 > 1)."
            )
            + (" No gap closes." if all(r.collisions == 0 for r in failed) else ""),
        ]
    return lines + [""]


def _figures(results: Sequence[Result], folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    n_max = max(r.case.n for r in results)
    dt_min = min(r.case.step_s for r in results)
    lags = sorted({r.case.lag_s for r in results})
    shown = [tau for tau in lags if tau in (0.0, 0.3, 0.4, 0.5)] or lags
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, scenario in zip(axes, ("sinusoid", "brake"), strict=True):
        for i, tau in enumerate(shown):
            for r in results:
                c = r.case
                if (c.scenario, c.n, c.step_s, c.lag_s) == (scenario, n_max, dt_min, tau):
                    ratio = r.error_ratio
                    ax.plot(range(2, len(ratio) + 2), ratio, color=f"C{i}",
                            linestyle="-" if c.enforced else "--", marker=".",
                            label=f"tau {tau:g} s, h {r.time_gap_s:.2f} s"
                            + ("" if c.enforced else " (not enforced)"))  # fmt: skip
        ax.axhline(1.0, color="k", linewidth=0.8)
        ax.set_title(f"{scenario}: N = {n_max}, dt = {dt_min:g} s")
        ax.set_xlabel("vehicle n")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("|e_n| / |e_(n-1)|")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / FIGURES[0], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, scenario in zip(axes, ("sinusoid", "brake"), strict=True):
        combos = sorted({(r.case.n, r.case.step_s) for r in results})
        for i, (n, dt) in enumerate(combos):
            for enforced in (True, False):
                rs = sorted((r for r in results if (r.case.scenario, r.case.n, r.case.step_s,
                             r.case.enforced) == (scenario, n, dt, enforced)),
                            key=lambda r: r.case.lag_s)  # fmt: skip
                ax.plot([r.case.lag_s for r in rs], [r.min_gap_m.min() for r in rs],
                        color=f"C{i}", linestyle="-" if enforced else "--", marker="o",
                        label=f"N {n}, dt {dt:g} s"
                        + ("" if enforced else " (h = 0.6 s)"))  # fmt: skip
        ax.axhline(0.0, color="k", linewidth=0.8)
        ax.set_title(scenario)
        ax.set_xlabel("actuator lag tau (s)")
        ax.set_ylabel("minimum bumper gap (m)")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / FIGURES[1], dpi=110)
    plt.close(fig)


def write_document(results: Sequence[Result], out: Path, quick: bool, wall_s: float) -> Path:
    """Write the document and its figures into `out`; returns the document's path."""
    out.mkdir(parents=True, exist_ok=True)
    _figures(results, out / "figures")
    enforced = [r for r in results if r.case.enforced]
    worst = max(r.worst for r in enforced)
    gap = min(float(r.min_gap_m.min()) for r in enforced)
    failed = sum(not r.passed for r in enforced)
    raised = sorted({(r.case.step_s, r.case.lag_s, r.why) for r in enforced if r.why})
    lines = [
        "# String stability with actuator lag",
        "",
        "<!-- Generated by `platoon stability" + (" --quick" if quick else "") + "` "
        "(studies/string_stability.py); do not edit by hand. -->",
        "",
        f"Generated by `platoon stability{' --quick' if quick else ''}`: {len(results)} runs, "
        f"{wall_s:.0f} s of wall time. Issue 9 point 4.",
        "",
        "## Verdict",
        "",
        f"In every case the enforcement admits: worst per-vehicle amplification **{worst:.4f}**, "
        f"smallest bumper gap **{gap:.2f} m**; "
        + (f"**{failed} case(s) FAIL**." if failed else "every case passes."),
        "",
        *_failures(enforced),
        "## Method",
        "",
        f"- A leader (vehicle 0) and N followers at equilibrium: spacing s_j + h v0, v0 = "
        f"{SPEED_MPS:g} m/s, every follower driven by the project's `FleetPlanner.accel` "
        "(eq 13, a = (lambda e + dv) / h, under eqs 5-10 and the no-collision guard told of the "
        "drivetrain), its drivetrain `FleetPlanner.actuate` (first-order lag tau, delay 0, "
        "`platoon.model.actuation`) and `integrate`. lambda = "
        f"{GAIN_PER_S:g} 1/s; vehicle length 4.88 m; `ahead_accel` is the realised acceleration "
        "of the vehicle ahead.",
        f"- **Sinusoid**: the leader's speed is prescribed, {SPEED_MPS:g} + "
        f"{SINE_AMPLITUDE_MPS:g} sin(2 pi t / {SINE_PERIOD_S:g}) m/s; full throttle (the "
        f"unsaturated law). {SINE_DURATION_S:g} s simulated; amplitudes are (max - min) / 2 over "
        "the second half (steady state). Ratios: spacing error |e_n| / |e_(n-1)| (n = 2..N) and "
        "speed amplitude V_n / V_(n-1) (n = 1..N).",
        "- **Brake**: the leader holds speed 0, so it brakes at a_min (eq 6, -5 m/s^2 through its "
        "own lag) to a stop; default throttle. Run until every vehicle has stopped (at most "
        f"{BRAKE_MAX_S:g} s). Ratios of the peak |e_n| over the run, and of the peak closing "
        "speed v_n - v_(n-1) of pair n over pair n-1 (every vehicle's speed amplitude is 25 m/s).",
        "- Steps dt = 0.1 and 0.01 s, the full simulated time at both (the suite is cheap).",
        f"- Each case twice: **enforced** (`stabilised`, issue 9 point 3: a time gap below the "
        f"string-stable bound is raised to it) and **not enforced** (h = {TIME_GAP_S:g} s).",
        f"- Pass: for the sinusoid (the linear loop the bound is about), per-vehicle "
        f"amplification <= 1 (to a numeric tolerance of {TOLERANCE:g}: <= {1 + TOLERANCE:g}) in "
        "both ratios; for the brake (every vehicle at a_min with the no-collision guard binding, "
        "a saturated manoeuvre, not that loop) no spacing error larger than the first "
        "follower's (max_n |e_n| / |e_1| <= 1); no collision (bumper gap <= 0) in any enforced "
        "case. The per-vehicle brake ratios are in the tables: local bumps of up to a few per "
        "cent occur there (issue 9 asks for <= 1 vehicle by vehicle; this is the measured "
        "difference). The minimum gap includes standstill, s_j - length = 0.68 m.",
        "",
        "The bound (models.md s5): with lag, G(s) = (s + lambda) / (h tau s^3 + h s^2 + "
        "(1 + lambda h) s + lambda), and |G(i w)| <= 1 for all w iff **h >= 2 tau** "
        "(Swaroop/Rajamani). The enforcement uses the exact bound of the loop the engine runs "
        "(`platoon/behaviour/stability.py`): constant acceleration over a step, v = q x, "
        "q = 2 (z - 1) / (dt (z + 1)), r = q (z - 1) / dt, drivetrain a_k = beta a_(k-1) + "
        "alpha u_(k-D), alpha = 1 - exp(-dt / tau), beta = 1 - alpha:",
        "",
        "    G(z) = alpha z^-D (lambda + q)"
        " / (h r (1 - beta/z) + alpha z^-D (lambda + q (1 + lambda h)))",
        "",
        "string stable iff the loop is stable and sup |G(e^(i w dt))| <= 1 on 0 < w < pi / dt "
        "(`peak_gain`, the column sup|G|); `stable_time_gap_s` bisects the smallest such h.",
        "",
        "Gaps raised by the enforcement:",
        "",
        *[f"- dt {dt:g} s, tau {tau:g} s: {why}" for dt, tau, why in raised],
        "",
        "## The issue's measure",
        "",
        "Sinusoid, N = 10: speed amplitude of vehicle 10 over vehicle 1 (the issue measured 1.02 "
        "at tau = 0.4 s and 1.19 at 0.5 s without enforcement).",
        "",
        *_cumulative(results),
        "",
        "## Results",
        "",
        "Ratios are the worst over the platoon (the largest per-vehicle amplification); the "
        "right-hand columns are the same case at h = 0.6 s, without the enforcement.",
        "",
    ]
    for scenario in ("sinusoid", "brake"):
        lines += [f"### {_TITLES[scenario]}", "", *_table(results, scenario), ""]
    lines += [
        "## Figures",
        "",
        "Spacing-error amplitude ratio vehicle by vehicle (solid: enforced, dashed: h = 0.6 s):",
        "",
        f"![amplification](figures/{FIGURES[0]})",
        "",
        "Minimum bumper gap against the lag (solid: enforced, dashed: h = 0.6 s):",
        "",
        f"![minimum gap](figures/{FIGURES[1]})",
        "",
    ]
    doc = out / "string_stability.md"
    doc.write_text("\n".join(lines), encoding="utf-8")
    return doc
