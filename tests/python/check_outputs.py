"""Reads a `confluent run` output directory with numpy and pandas alone, as a user
would, and checks its contents are consistent. Usage: check_outputs.py DIR"""
import json
import sys

import numpy as np
import pandas as pd

out = sys.argv[1]
summary = json.load(open(f"{out}/summary.json"))
n = summary["cells"]
xy = np.load(f"{out}/positions.npy")
assert xy.shape == (n, 2) and xy.dtype == np.float64, xy.shape
box = np.sqrt(n * summary["scene"]["tissue"]["preferred_area"])
assert ((0 <= xy) & (xy < box)).all(), "positions lie in the box"
area = np.load(f"{out}/area.npy")
assert area.shape == (n,)
assert abs(area.sum() - box * box) < 1e-9 * box * box, "Voronoi areas tile the box"
for name in ["p0", "perimeter", "theta"]:
    assert np.load(f"{out}/{name}.npy").shape == (n,), name
msd = pd.read_csv(f"{out}/msd.csv")
assert list(msd.columns) == ["t", "msd", "q", "energy_per_cell"]
assert (msd.dtypes == np.float64).all(), msd.dtypes
assert len(msd) == summary["samples"] and msd["msd"].iloc[0] == 0.0
t = msd["t"].to_numpy()
fit = t >= summary["scene"]["run"]["fit_from_step"] * summary["scene"]["run"]["dt"]
slope = np.polyfit(t[fit], msd["msd"].to_numpy()[fit], 1)[0]
assert abs(slope / 4 - summary["D"]) < 1e-9 * abs(summary["D"]) + 1e-15, (slope / 4, summary["D"])
assert abs(msd["q"].mean() - summary["q_mean"]) < 1e-12
print(f"outputs in {out}: {n} cells, D = {summary['D']:.4e} (numpy refit agrees), q = {summary['q_mean']:.4f}")
