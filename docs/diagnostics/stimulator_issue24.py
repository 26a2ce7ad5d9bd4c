"""Issue 24: afsmc's Table 1 rows with its stimulator on and off (a diagnostic, not part of
the package). For each plant and scenario, seeds 0-4, prints mean MAE, worst max knee and
hip (deg), mean ATMA (%), the worst seed's full-scale spikes per stride and the lost legs.

    PYTHONPATH=$PWD python docs/diagnostics/stimulator_issue24.py replayed_grf contact biped
"""

from __future__ import annotations

import sys

import numpy as np

from fes_mujoco.studies.runner import RunSpec, execute

SCENARIOS = ("fixed", "disturbance", "time_varying", "fatigue")
VARIANTS = (("off", (("stim_rate_limit", None), ("stim_min_burst_s", 0.0))), ("on", ()))


def row(plant: str, scenario: str, overrides) -> str:
    ms = [execute(RunSpec(controller="afsmc", plant=plant, scenario=scenario, seed=seed,
                          overrides=overrides, convergence=False)).result["metrics"]
          for seed in range(5)]

    def col(key):
        return np.array([m[key] for m in ms], dtype=float)

    lost = sum(bool(m.get("lost_leg")) for m in ms)
    return (f"mean MAE {col('mae_mean_deg').mean():.3f} (SD {col('mae_mean_deg').std():.3f}), "
            f"max knee {col('max_knee_deg').max():.2f}, max hip {col('max_hip_deg').max():.2f}, "
            f"ATMA {col('atma_pct').mean():.2f}, spikes {col('stim_spikes_per_stride').max():.2f}"
            f", lost {lost}")


if __name__ == "__main__":
    for plant in sys.argv[1:] or ("replayed_grf", "contact"):
        for scenario in SCENARIOS:
            for name, overrides in VARIANTS:
                print(f"{plant} {scenario} stimulator {name}: {row(plant, scenario, overrides)}",
                      flush=True)
