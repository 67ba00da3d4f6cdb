"""Box plots of a study's key metrics, per controller and family (matplotlib, PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["KEY_METRICS", "box_plots"]

#: metric -> axis label
KEY_METRICS = {"settling_time_5_s": "settling time, 5 % (s)", "overshoot_percent": "overshoot (%)",
               "rms_voltage_V": "RMS motor voltage (V)", "steady_state_error_m": "steady-state error (m)"}
#: what a controller's empty slot means, where a metric can be undefined for every run
EMPTY = {"settling_time_5_s": "none settles", "overshoot_percent": "none defined"}


def box_plots(rows: list[dict], controllers, families, out_dir, *, prefix: str = "robustness_") -> list[Path]:
    """One PNG per key metric: a panel per family, a box per controller over the runs where it is defined.

    Each tick label carries how many of the controller's runs that is (``4.6 32/32``); a controller with
    none (a family under which it never settles, say) gets no box, and its slot says so
    (:data:`EMPTY`) rather than standing blank.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for metric, label in KEY_METRICS.items():
        fig, axes = plt.subplots(1, len(families), figsize=(2.2 + 2.0 * len(families), 3.4), sharey=True, squeeze=False)
        for ax, fam in zip(axes[0], families):
            data, runs = [], []
            for c in controllers:
                mine = [r for r in rows if r["controller"] == c and r["family"] == fam]
                v = np.array([r[metric] for r in mine if r[metric] is not None], dtype=float)
                data.append(v[np.isfinite(v)])
                runs.append(len(mine))
            ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=True)
            for i, d in enumerate(data):
                if not d.size and runs[i]:
                    ax.text(i + 1, 0.5, EMPTY.get(metric, "none defined"), transform=ax.get_xaxis_transform(),
                            rotation=90, ha="center", va="center", fontsize=7, color="0.4")
            # a design file by its stem (examples/ars_design.json: ars_design), so the labels fit
            names = [Path(c).stem if c.endswith(".json") else c for c in controllers]
            ax.set_xticks(range(1, len(controllers) + 1), [f"{n} {d.size}/{k}" for n, d, k in zip(names, data, runs)],
                          rotation=60, fontsize=7)
            ax.set_title(fam, fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
        axes[0][0].set_ylabel(label)
        fig.tight_layout()
        p = Path(out_dir) / f"{prefix}{metric}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
