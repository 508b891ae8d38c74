"""Per-call overhead of Simulation.step against the CLI, at N = 1024.

    python bindings/python/bench/step_overhead.py [--bin target/release/confluent]

Times, per step, on the default scene at N = 1024 after 1000 relaxation steps: the CLI
(`confluent run`, its summary's wall_seconds over its relaxation and production steps), one step(K) call,
and K step(1) calls; then the cost of one call that steps nothing (step(0): the
binding's own overhead), of reading p0 (a view) and positions (a copy). Each
figure is the best of REPEATS blocks, since the machine may be shared.
"""

import argparse
import json
import pathlib
import subprocess
import tempfile
import time

import confluent

K = 2000
REPEATS = 5
SCENE = {"tissue.cells": 1024, "run.relax_steps": 1000, "run.steps": 10_000_000, "run.checkpoint_every": 0}


def best(f, repeats=REPEATS):
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return min(out)


def main():
    ap = argparse.ArgumentParser()
    root = pathlib.Path(__file__).resolve().parents[3]
    ap.add_argument("--bin", default=str(root / "target" / "release" / "confluent"))
    args = ap.parse_args()

    cli = []
    for r in range(REPEATS):
        with tempfile.TemporaryDirectory() as d:
            sets = ["tissue.cells=1024", "run.relax_steps=1000", f"run.steps={K}", "run.checkpoint_every=0"]
            cmd = [args.bin, "run", "--quiet", "--out", f"{d}/run"] + [a for s in sets for a in ("--set", s)]
            subprocess.run(cmd, check=True, capture_output=True)
            s = json.loads(pathlib.Path(f"{d}/run/summary.json").read_text())
            cli.append(s["wall_seconds"] / (s["steps"] + s["relax_steps"]))
    cli_step = min(cli)

    sim = confluent.Simulation(**SCENE)
    sim.step(1000)  # the relaxation, as the CLI run has
    one_call = best(lambda: sim.step(K)) / K

    def many():
        for _ in range(K):
            sim.step(1)

    many_calls = best(many) / K

    def empty():
        for _ in range(K):
            sim.step(0)

    noop = best(empty) / K
    view = best(lambda: [sim.p0 for _ in range(K)]) / K
    copy = best(lambda: [sim.positions for _ in range(K)]) / K

    us = 1e6
    print(f"N = 1024, K = {K} steps per block, best of {REPEATS}")
    print(f"CLI confluent run:        {cli_step * us:8.2f} us/step")
    print(f"Simulation.step(K):       {one_call * us:8.2f} us/step")
    print(f"K x Simulation.step(1):   {many_calls * us:8.2f} us/step")
    print(f"per-call overhead:        {(many_calls - one_call) * us:8.2f} us (step(1) against step(K))")
    print(f"step(0), the call alone:  {noop * us:8.2f} us")
    print(f"sim.p0 (a view):          {view * us:8.2f} us")
    print(f"sim.positions (a copy):   {copy * us:8.2f} us")


if __name__ == "__main__":
    main()
