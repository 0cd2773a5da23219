"""A study's numbers: the paper-layout tables (seed means, % changes) and the fitted lines.

Measures (the paper's, `platoon.metrics.moe`): per seed, the means over all vehicles that
completed their trip of travel time, delay (eq 18) and fuel; per case, the mean of those over the
seeds, and its percentage change against the baseline column (no platooning for Table 3, 0 % MPR
for Table 4): 100 (case - baseline) / baseline, negative for a reduction, as the paper prints.
For the scatter plots each seed's run is compared with the same seed's baseline (paired: the
arrivals of one seed are the same in every case, and its CAVs at a lower penetration are a subset
of those at a higher one, since `draw_arrivals` draws classes from the same uniforms).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from platoon.metrics import MEASURES
from studies.study import Study

#: Row labels of the paper's tables, per measure.
MEASURE_LABELS = {
    "travel_time_s": "Travel Time (s)",
    "delay_s": "Total Delay (s)",
    "fuel_l": "Fuel (l)",
}
CHANGE_LABELS = {
    "travel_time_s": "Travel Time Reduction (%)",
    "delay_s": "Delay Reduction (%)",
    "fuel_l": "Fuel Consumption Reduction (%)",
}
_DIGITS = {"travel_time_s": 2, "delay_s": 2, "fuel_l": 4}


def percent_change(value: float, baseline: float) -> float:
    """100 (value - baseline) / baseline: negative for a reduction, as in the paper's tables."""
    return 100.0 * (value - baseline) / baseline


def fmt_number(v: float, digits: int = 2) -> str:
    """`v` with `digits` decimals, or "n/a" when it is not finite (no fit, no trips)."""
    return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"


@dataclass(frozen=True)
class Table:
    """A table in the paper's layout: per column, the mean over the seeds of each measure, and its
    % change against the first column (None there)."""

    columns: tuple[str, ...]
    means: dict[str, tuple[float, ...]]
    change_pct: dict[str, tuple[float | None, ...]]

    def rows(self) -> list[tuple[str, list[str]]]:
        """Row label and formatted cells, the paper's six rows."""
        out = [
            (MEASURE_LABELS[m], [f"{v:.{_DIGITS[m]}f}" for v in self.means[m]]) for m in MEASURES
        ]
        out += [
            (CHANGE_LABELS[m], ["" if v is None else f"{v:.2f}" for v in self.change_pct[m]])
            for m in MEASURES
        ]
        return out


def table(study: Study, drag: bool) -> Table:
    """The study's table for one drag switch."""
    means: dict[str, tuple[float, ...]] = {}
    change: dict[str, tuple[float | None, ...]] = {}
    for m in MEASURES:
        col = tuple(
            float(np.mean([study.run_of(i, s, drag).measure(m) for s in study.seeds]))
            for i in range(len(study.cases))
        )
        means[m] = col
        change[m] = (None, *(percent_change(v, col[0]) for v in col[1:]))
    return Table(tuple(c.label for c in study.cases), means, change)


def seed_changes(study: Study, drag: bool, measure: str) -> tuple[list[float], list[float]]:
    """The scatter points: (penetration %, % change of one seed's run against the same seed's
    baseline run), for every non-baseline case and seed."""
    x: list[float] = []
    y: list[float] = []
    for i, case in enumerate(study.cases[1:], start=1):
        for s in study.seeds:
            base = study.run_of(0, s, drag).measure(measure)
            x.append(100.0 * case.penetration)
            y.append(percent_change(study.run_of(i, s, drag).measure(measure), base))
    return x, y


@dataclass(frozen=True)
class Fit:
    """A least-squares line y = slope x / 100 + intercept over penetration x in %: slope in %
    per 100 % MPR (the paper's figure captions), and R^2."""

    slope_pct_per_100: float
    intercept_pct: float
    r2: float


def fit_line(x_pct: Sequence[float], y_pct: Sequence[float]) -> Fit:
    """Fit y against x (both %); NaN where fewer than two distinct x."""
    x = np.asarray(x_pct, dtype=np.float64) / 100.0
    y = np.asarray(y_pct, dtype=np.float64)
    if x.size < 2 or np.ptp(x) == 0.0:
        return Fit(math.nan, math.nan, math.nan)
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    total = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(residual**2)) / total if total > 0.0 else math.nan
    return Fit(float(slope), float(intercept), r2)
