"""A study's figures (PNG, matplotlib with the Agg backend, imported only when drawing).

Table 4: `fig_travel_time.png`, `fig_delay.png`, `fig_fuel.png` (every seed as a point, the
fitted line, its slope in % per 100 % MPR and R^2: the paper's Figures 2-4). Table 3:
`fig_configurations.png` (the % changes as bars).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from platoon.metrics import MEASURES
from studies.cases import PAPER_FITS
from studies.study import Study
from studies.tables import CHANGE_LABELS, fit_line, fmt_number, seed_changes, table


def plot_fits(study: Study, out_dir: Path) -> list[Path]:
    """Table 4's scatter plots (paper Figures 2-4): every seed a point, the fitted line, slope and
    R^2 on the figure; one figure per measure, a series per drag switch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = {"travel_time_s": "travel_time", "delay_s": "delay", "fuel_l": "fuel"}
    titles = {"travel_time_s": "travel time", "delay_s": "delay", "fuel_l": "fuel consumption"}
    paths = []
    for m in MEASURES:
        fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
        notes = []
        for d, colour, marker in ((False, "tab:blue", "o"), (True, "tab:orange", "^")):
            if d not in study.drag:
                continue
            x, y = seed_changes(study, d, m)
            fit = fit_line(x, y)
            label = "drag reduction on" if d else "drag reduction off"
            ax.scatter(x, y, s=18, c=colour, marker=marker, alpha=0.75, label=label)
            if math.isfinite(fit.slope_pct_per_100):
                xs = np.array([min(x), max(x)])
                ax.plot(xs, fit.slope_pct_per_100 * xs / 100.0 + fit.intercept_pct, c=colour)
                notes.append(
                    f"{label}: slope {fit.slope_pct_per_100:+.2f} % per 100 % MPR, "
                    f"R$^2$ = {fmt_number(fit.r2)}"
                )
        ax.axhline(0.0, c="0.6", lw=0.8)
        ax.set_xlabel("market penetration rate of CAVs (%)")
        ax.set_ylabel(f"change in {titles[m]} (%)")
        ax.set_title(f"Change in {titles[m]}, all vehicles (paper slope {PAPER_FITS[m][0]:g} %)")
        ax.text(
            0.02, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=8, va="bottom",
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"},
        )  # fmt: skip
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        path = out_dir / f"fig_{names[m]}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_configurations(study: Study, out_dir: Path) -> list[Path]:
    """Table 3 as bars: % change of each measure per configuration, per drag switch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(MEASURES), figsize=(11.0, 3.8), dpi=110, sharey=False)
    labels = [c.label for c in study.cases[1:]]
    xs = np.arange(len(labels))
    for ax, m in zip(axes, MEASURES, strict=True):
        width = 0.8 / len(study.drag)
        for k, d in enumerate(study.drag):
            values = [v or 0.0 for v in table(study, d).change_pct[m][1:]]
            ax.bar(xs + (k - (len(study.drag) - 1) / 2) * width, values, width,
                   label="drag reduction on" if d else "drag reduction off")  # fmt: skip
        ax.axhline(0.0, c="0.4", lw=0.8)
        ax.set_xticks(xs, labels)
        ax.set_title(CHANGE_LABELS[m].replace(" Reduction", " change"), fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "fig_configurations.png"
    fig.savefig(path)
    plt.close(fig)
    return [path]
