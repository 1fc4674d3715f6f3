"""Run a sweep on Dask: gains x noise levels on every engine, on a local Dask cluster.

Give an address (``python examples/dask_sweep.py tcp://scheduler:8786``) to use a running cluster; the
trajectories are bit-identical to a serial or process run of the same experiment.

Run: python examples/dask_sweep.py
"""

import sys
import tempfile

import pandas as pd

from harness import parse, run_experiment

experiment = parse(
    """
[experiment]
name = "dask_sweep"
seeds = [0, 1]
[[scenario]]
name = "noisy_step"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 1.0
noise_std = [0.0, 1e-4]
[[controller]]
label = "model_free"
type = "model_free"
params = { kp = 25.0, kd = 10.0 }
grid = { gamma_fraction = [0.25, 0.5] }
""",
    source="examples/dask_sweep.py",
)

if __name__ == "__main__":
    address = sys.argv[1] if len(sys.argv) > 1 else None
    with tempfile.TemporaryDirectory() as out:
        summary = run_experiment(
            experiment, out, executor="dask", workers=2, address=address, progress=False, report=False
        )
        cases = pd.read_parquet(f"{out}/cases.parquet")
        print(cases.groupby(["noise_std", "engine"])["iae"].mean().unstack())
        print(
            f"{summary.cases} cases on dask: {summary.statuses}; "
            f"{summary.independent}/{summary.groups} engine-independent; "
            f"{summary.duplicates} noise-free cases of seed 1 not run (the same runs as seed 0's)"
        )
        assert summary.statuses == {"ok": summary.cases}
