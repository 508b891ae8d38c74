"""trajectory.gsd read with HOOMD's own reader (gsd.hoomd), as a user would: frames,
positions against positions.npy, images against the run's MSD, logged fields; and a
run killed with SIGKILL and resumed.

Runs the `confluent` binary named by CONFLUENT_BIN (default: target/release/confluent).
"""
import os
import signal
import subprocess
import time

import gsd.hoomd
import numpy as np
import pandas as pd
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.environ.get("CONFLUENT_BIN", os.path.join(ROOT, "target", "release", "confluent"))
FIELDS = ["p0", "area", "perimeter", "theta", "cluster_pref", "cluster_shape"]
N, STEPS, EVERY = 256, 2000, 100


def confluent(out, *sets, extra=()):
    cmd = [BIN, "run", "--quiet", "--out", str(out), *extra]
    # A resumed run continues the scene of its checkpoint: it takes no --set.
    for s in [] if "--resume" in extra else sets:
        cmd += ["--set", s]
    return cmd


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("traj") / "run"
    subprocess.run(
        confluent(
            out,
            f"tissue.cells={N}",
            "run.relax_steps=200",
            f"run.steps={STEPS}",
            "run.msd_every=50",
            "observe.rigidity=true",
            "observe.every=50",
            f"output.trajectory_every={EVERY}",
            "output.trajectory_fields=" + ",".join(FIELDS),
        ),
        check=True,
    )
    return out


def test_frames_and_box(run):
    with gsd.hoomd.open(str(run / "trajectory.gsd"), "r") as t:
        assert len(t) == STEPS // EVERY + 1
        side = np.sqrt(N)
        for k, f in enumerate(t):
            assert f.configuration.step == k * EVERY
            assert f.configuration.dimensions == 2
            np.testing.assert_array_equal(f.configuration.box, [side, side, 1, 0, 0, 0])
            assert f.particles.N == N
            assert f.particles.position.dtype == np.float32
            assert (f.particles.position[:, 2] == 0).all()
            half = np.float32(side / 2)
            assert ((-half <= f.particles.position[:, :2]) & (f.particles.position[:, :2] < half)).all()


def test_last_frame_is_the_final_state(run):
    with gsd.hoomd.open(str(run / "trajectory.gsd"), "r") as t:
        last = t[-1]
    side = np.sqrt(N)
    xy = np.load(run / "positions.npy")
    mapped = (last.particles.position[:, :2].astype(np.float64) + side / 2) % side
    # Periodic difference, within the float32 rounding of the centred positions.
    d = (mapped - xy + side / 2) % side - side / 2
    ulp = np.spacing(np.float32(side / 2))
    assert np.abs(d).max() <= ulp, np.abs(d).max()
    for f in ["p0", "area", "perimeter", "theta", "cluster_pref", "cluster_shape"]:
        np.testing.assert_array_equal(last.log[f"particles/{f}"], np.load(run / f"{f}.npy"), err_msg=f)


def test_images_give_the_msd(run):
    side = np.sqrt(N)
    msd = pd.read_csv(run / "msd.csv")
    with gsd.hoomd.open(str(run / "trajectory.gsd"), "r") as t:
        unwrapped = [
            f.particles.position[:, :2].astype(np.float64) + f.particles.image[:, :2] * side for f in t
        ]
        steps = [f.configuration.step for f in t]
        crossed = any((f.particles.image != 0).any() for f in t)
    assert crossed, "no cell crossed the box: the images were not exercised"
    dt = 0.01
    ulp = float(np.spacing(np.float32(side / 2)))
    compared = 0
    for step, u in zip(steps, unwrapped):
        rows = msd[np.isclose(msd["t"], step * dt, rtol=0, atol=dt / 10)]
        if rows.empty:
            continue
        want = rows["msd"].iloc[0]
        got = ((u - unwrapped[0]) ** 2).sum(axis=1).mean()
        # Each displacement carries two float32 roundings.
        assert abs(got - want) <= 4 * ulp * (2 * np.sqrt(want) + 4 * ulp), (step, got, want)
        compared += 1
    assert compared == len(steps)


def test_logged_fields(run):
    with gsd.hoomd.open(str(run / "trajectory.gsd"), "r") as t:
        for f in t:
            assert sorted(f.log) == sorted(f"particles/{x}" for x in FIELDS)
            for x in FIELDS:
                v = f.log[f"particles/{x}"]
                assert v.shape == (N,), x
                assert v.dtype == (np.int32 if x.startswith("cluster") else np.float64), x
            area = f.log["particles/area"]
            assert abs(area.sum() - N) < 1e-9 * N, "the Voronoi areas tile the box"


def test_a_killed_run_reads_and_resumes_each_frame_once(tmp_path):
    sets = ["tissue.cells=1024", "run.relax_steps=500", "run.steps=12000",
            "run.checkpoint_every=2500", "output.trajectory_every=200", "output.trajectory_fields=theta"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    subprocess.run(confluent(whole, *sets), check=True)
    killed = 0
    stamp = lambda: (cut / "checkpoint.json").stat().st_mtime_ns if (cut / "checkpoint.json").exists() else None
    for _ in range(3):
        # Killed a moment after a new checkpoint: between checkpoints, amid frames.
        before = stamp()
        extra = ("--resume",) if before is not None else ()
        p = subprocess.Popen(confluent(cut, *sets, extra=extra), stderr=subprocess.DEVNULL)
        while p.poll() is None and stamp() == before:
            time.sleep(0.01)
        time.sleep(0.1)
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
            killed += 1
        p.wait()
        with gsd.hoomd.open(str(cut / "trajectory.gsd"), "r") as t:
            assert [f.configuration.step for f in t] == [200 * k for k in range(len(t))]
        if (cut / "summary.json").exists():
            break
    assert killed >= 1
    if not (cut / "summary.json").exists():
        subprocess.run(confluent(cut, *sets, extra=("--resume",)), check=True)
    with gsd.hoomd.open(str(whole / "trajectory.gsd"), "r") as a, gsd.hoomd.open(
        str(cut / "trajectory.gsd"), "r"
    ) as b:
        assert len(a) == len(b) == 61
        for fa, fb in zip(a, b):
            np.testing.assert_array_equal(fa.particles.position, fb.particles.position)
            np.testing.assert_array_equal(fa.particles.image, fb.particles.image)
            np.testing.assert_array_equal(fa.log["particles/theta"], fb.log["particles/theta"])
