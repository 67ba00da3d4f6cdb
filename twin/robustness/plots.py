"""Box plots of a study's key metrics, per controller and family (matplotlib, PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["KEY_METRICS", "box_plots"]

#: metric -> axis label
KEY_METRICS = {"settling_time_5_s": "settling time, 5 % (s)", "overshoot_percent": "overshoot (%)",
               "rms_voltage_V": "RMS motor voltage (V)", "steady_state_error_m": "steady-state error (m)"}


def box_plots(rows: list[dict], controllers, families, out_dir, *, prefix: str = "robustness_") -> list[Path]:
    """One PNG per key metric: a panel per family, a box per controller (runs where it is defined)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for metric, label in KEY_METRICS.items():
        fig, axes = plt.subplots(1, len(families), figsize=(2.2 + 2.0 * len(families), 3.4), sharey=True, squeeze=False)
        for ax, fam in zip(axes[0], families):
            data = []
            for c in controllers:
                v = np.array([r[metric] for r in rows if r["controller"] == c and r["family"] == fam
                              and r[metric] is not None], dtype=float)
                data.append(v[np.isfinite(v)])
            ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=True)
            # a design file by its stem (examples/ars_design.json: ars_design), so the labels fit
            ax.set_xticks(range(1, len(controllers) + 1), [Path(c).stem if c.endswith(".json") else c
                                                            for c in controllers], rotation=60, fontsize=7)
            ax.set_title(fam, fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
        axes[0][0].set_ylabel(label)
        fig.tight_layout()
        p = Path(out_dir) / f"{prefix}{metric}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
