"""The Python bindings against the command line, bit for bit, and their errors.

The command line is the binary in $CONFLUENT_BIN (default: target/release/confluent
of this repository; `cargo build --release -p confluent` makes it).
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import confluent

ROOT = pathlib.Path(__file__).resolve().parents[3]
HEX64 = ROOT / "examples" / "data" / "hex64.txt"

# Small but complete: relaxation, production with samples, the rigidity observers,
# a substrate (the default disorder), checkpoints on the way.
SCENE = """
[tissue]
cells = 64
[run]
relax_steps = 150
steps = 600
msd_every = 50
checkpoint_every = 400
seed = 7
[observe]
rigidity = true
every = 100
"""


def cli():
    path = pathlib.Path(os.environ.get("CONFLUENT_BIN", ROOT / "target" / "release" / "confluent"))
    if not path.exists():
        pytest.fail(f"no confluent binary at {path}: build it (cargo build --release -p confluent) or set CONFLUENT_BIN")
    return str(path)


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def read_point_file(path):
    rows = [l.split() for l in pathlib.Path(path).read_text().splitlines() if l.strip() and not l.startswith("#")]
    header = rows[0]
    lx = float(header[1])
    ly = float(header[2]) if len(header) == 3 else lx
    cols = np.array([[float(v) for v in r] for r in rows[1:]])
    return cols[:, 0], cols[:, 1], cols[:, 2], lx, ly


def cli_forces(path, *args):
    out = subprocess.run([cli(), "forces", str(path), *args], check=True, capture_output=True, text=True).stdout
    lines = out.splitlines()
    energy = float(lines[-1].split()[2])
    table = np.array([[float(v) for v in l.split()] for l in lines[:-1]])
    return table, energy


def check_forces_equal(path, moduli, args):
    x, y, p0, lx, ly = read_point_file(path)
    table, energy = cli_forces(path, *args)
    f = confluent.forces(x, y, p0, lx, ly, **moduli)
    for k, name in enumerate(["area", "perimeter", "fx", "fy"]):
        assert np.array_equal(bits(f[name]), bits(table[:, k])), name
    assert np.float64(f["energy"]).view(np.uint64) == np.float64(energy).view(np.uint64)


def test_forces_equal_the_cli_bit_for_bit(tmp_path):
    check_forces_equal(HEX64, {}, [])
    # A shaken random configuration, with other moduli and a rectangular box.
    rng = np.random.default_rng(5)
    n, lx, ly = 300, 20.0, 15.0
    x, y = rng.uniform(0, lx, n), rng.uniform(0, ly, n)
    p0 = rng.normal(3.8, 0.1, n)
    path = tmp_path / "random.txt"
    path.write_text(f"{n} {lx!r} {ly!r}\n" + "".join(f"{a!r} {b!r} {c!r}\n" for a, b, c in zip(x.tolist(), y.tolist(), p0.tolist())))
    check_forces_equal(path, {"ka": 0.7, "kp": 1.3, "a0": 0.9}, ["--ka", "0.7", "--kp", "1.3", "--a0", "0.9"])


def test_forces_errors_are_value_errors_naming_the_problem():
    x, y, p0, lx, ly = read_point_file(HEX64)
    dup_x, dup_y = x.copy(), y.copy()
    dup_x[5], dup_y[5] = x[2], y[2]
    cases = [
        ((dup_x, dup_y, p0, lx), {}, "cells 2 and 5 coincide"),
        ((x, y[1:], p0, lx), {}, "one length"),
        ((np.where(np.arange(len(x)) == 3, np.nan, x), y, p0, lx), {}, "x[3] = NaN is not finite"),
        ((x[:3], y[:3], p0[:3], lx), {}, "too few"),
        ((x, y, p0, lx), {"ka": -1.0}, "ka must be finite and non-negative"),
        ((x, y, p0, -2.0), {}, "box sides must be finite and positive"),
        ((np.stack([x, x]), y, p0, lx), {}, "x must be one-dimensional"),
        ((["a"] * 3, y, p0, lx), {}, "x: not an array of numbers"),
        ((x, y, p0 * 1e300, lx), {"kp": 1e300}, "overflow"),
    ]
    for args, kw, what in cases:
        with pytest.raises(ValueError) as e:
            confluent.forces(*args, **kw)
        assert what in str(e.value), (what, str(e.value))
    # A scalar p0 is every cell's.
    f = confluent.forces(x, y, 3.8, lx)
    g = confluent.forces(x, y, np.full(len(x), 3.8), lx)
    assert np.array_equal(bits(f["fx"]), bits(g["fx"]))


def run_cli(tmp_path, scene_text, name="cli"):
    scene = tmp_path / "scene.toml"
    scene.write_text(scene_text)
    out = tmp_path / name
    subprocess.run([cli(), "run", str(scene), "--out", str(out), "--quiet"], check=True, capture_output=True)
    return scene, out


# Everything but the timings; `build` too: the extension must be built with the
# CLI's target flags (the repository's .cargo/config.toml) to give its bits.
COMPARED = ["D", "D_stderr", "q_mean", "energy_per_cell", "steps", "relax_steps", "cells", "samples", "mesh", "observables", "substrate", "scene", "build"]


def check_equal_to_run(sim, out):
    for name, got in [
        ("positions", sim.positions),
        ("p0", sim.p0),
        ("area", sim.area),
        ("perimeter", sim.perimeter),
        ("theta", sim.theta),
    ]:
        assert np.array_equal(bits(got), bits(np.load(out / f"{name}.npy"))), name
    written = json.loads((out / "summary.json").read_text())
    summary = sim.summary()
    for k in COMPARED:
        assert summary[k] == written[k], k
    obs = sim.observe()
    for name in ["pref", "shape"]:
        assert np.array_equal(obs[f"cluster_{name}"], np.load(out / f"cluster_{name}.npy"))
    table = np.genfromtxt(out / "observables.csv", delimiter=",", names=True)
    for col in table.dtype.names:
        assert np.array_equal(bits(obs[col]), bits(table[col]), equal_nan=False) or np.array_equal(obs[col], table[col], equal_nan=True), col


def test_simulation_stepped_to_the_end_equals_the_cli_run(tmp_path):
    scene, out = run_cli(tmp_path, SCENE)
    sim = confluent.Simulation(str(scene))
    # Uneven chunks: the bits do not depend on how the steps are split.
    while not sim.done:
        sim.step(37)
    assert sim.steps == sim.total_steps == 750
    check_equal_to_run(sim, out)
    with pytest.raises(RuntimeError, match="the run is finished"):
        sim.step()


def test_a_renumbered_run_reads_in_the_scene_s_numbering(tmp_path):
    # Renumbered every 40 steps: the bindings' columns, the CLI's files and a
    # checkpoint's restore all give the cells in the scene's numbering.
    text = SCENE.replace("seed = 7", "seed = 7\nresort_every = 40")
    scene, out = run_cli(tmp_path, text)
    assert json.loads((out / "summary.json").read_text())["mesh"]["renumberings"] == 18
    with pytest.warns(UserWarning, match="renumbers the cells"):
        sim = confluent.Simulation(str(scene))
    sim.step(333)
    again = confluent.Simulation.restore(sim.checkpoint())
    for s in [sim, again]:
        s.step(10_000)
        check_equal_to_run(s, out)
    with pytest.warns(UserWarning, match="6.3 times as long"):
        cell = confluent.Simulation({"tissue.cells": 64, "disorder.kind": "cell", "run.relax_steps": 0, "run.steps": 100, "run.resort_every": 3})
    cell.step(10)
    cell.set_p0(np.linspace(3.7, 3.9, 64))
    cell.step(10)
    assert np.array_equal(cell.p0, np.linspace(3.7, 3.9, 64))
    with pytest.raises(ValueError):
        cell.p0[0] = 1.0


def test_checkpoints_restore_exactly_and_read_the_cli_s(tmp_path):
    scene, out = run_cli(tmp_path, SCENE)
    sim = confluent.Simulation(pathlib.Path(scene))
    sim.step(333)
    text = sim.checkpoint(tmp_path / "cp.json")
    for source in [text, tmp_path / "cp.json", str(tmp_path / "cp.json")]:
        again = confluent.Simulation.restore(source)
        assert again.steps == 333
        again.step(10_000)
        check_equal_to_run(again, out)
    # The CLI's checkpoint of its finished run.
    finished = confluent.Simulation.restore(out)
    assert finished.done
    check_equal_to_run(finished, out)


def test_run_equals_the_cli(tmp_path):
    _, out = run_cli(tmp_path, SCENE)
    summary = confluent.run(SCENE, out=tmp_path / "py")
    for name in ["positions", "p0", "theta", "area"]:
        a, b = np.load(out / f"{name}.npy"), np.load(tmp_path / "py" / f"{name}.npy")
        assert np.array_equal(bits(a), bits(b)), name
    written = json.loads((out / "summary.json").read_text())
    assert all(summary[k] == written[k] for k in COMPARED)
    again = confluent.run(out=tmp_path / "py", resume=True)
    assert again["D"] == summary["D"]
    with pytest.raises(RuntimeError, match="finished run"):
        confluent.run(SCENE, out=tmp_path / "py")
    with pytest.raises(ValueError, match="give no scene"):
        confluent.run(SCENE, out=tmp_path / "py", resume=True)


# Long enough (some seconds) for a Ctrl-C to land mid-run.
LONG = """
[tissue]
cells = 256
[run]
relax_steps = 500
steps = 300000
checkpoint_every = 2000
"""

STOPPED = """
import sys, confluent
try:
    confluent.run(sys.argv[1], out=sys.argv[2])
    print("finished")
except KeyboardInterrupt as e:
    print("KeyboardInterrupt:", e)
"""


def test_ctrl_c_stops_a_run_at_a_checkpoint_and_resume_finishes_it(tmp_path):
    """A run holds no GIL, so Python's Ctrl-C used to wait for its end: now it
    stops the run after its current step, writes a checkpoint of that step and
    raises KeyboardInterrupt; resume=True gives the bits of the CLI's run."""
    scene, cli_out = run_cli(tmp_path, LONG)
    out = tmp_path / "py"
    p = subprocess.Popen([sys.executable, "-c", STOPPED, LONG, str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "checkpoint.json").exists():
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < deadline, "no checkpoint after 120 s"
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 0, stderr
    assert stdout.startswith("KeyboardInterrupt: the run in") and "resume=True" in stdout, stdout
    assert not (out / "failed.json").exists() and not (out / "summary.json").exists()
    at = json.loads((out / "checkpoint.json").read_text())["state"]["step"]
    assert f"stopped at step {at}," in stdout, stdout
    confluent.run(out=out, resume=True)
    for name in ["positions", "theta", "area", "perimeter"]:
        a, b = np.load(cli_out / f"{name}.npy"), np.load(out / f"{name}.npy")
        assert np.array_equal(bits(a), bits(b)), f"{name} after a stop at step {at}"


SMALL = {"tissue.cells": 64, "run.relax_steps": 0, "run.steps": 100}


def test_scene_forms_and_overrides():
    a = confluent.Simulation(**SMALL)
    b = confluent.Simulation({"tissue.cells": 64, "run.relax_steps": 0}, **{"run.steps": 100})
    c = confluent.Simulation("[tissue]\ncells = 64\n[run]\nrelax_steps = 0\nsteps = 100\n")
    d = confluent.Simulation({"tissue.cells": 32, "run.steps": 5, "run.relax_steps": 0}, **SMALL)
    for s in [b, c, d]:
        assert s.scene == a.scene
        assert np.array_equal(bits(s.positions), bits(a.positions))
    assert a.cells == 64 and a.t == 0.0 and a.box_side == 8.0


def test_scene_errors_name_the_key_and_where_it_came_from(tmp_path):
    cases = [
        ({"tissue.cels": 64}, {}, "the scene dict `tissue.cels`: unknown key"),
        (None, {"tissue.cels": 64}, "overrides `tissue.cels`: unknown key"),
        (None, {"run.dt": 1.0}, "`run.dt` = 1.0 (from overrides)"),
        ({"run.dt": 1.0}, {}, "(from the scene dict)"),
        ("[tissue]\ncells = 4\n", {}, "`tissue.cells` = 4"),
        (str(tmp_path / "missing.toml"), {}, "reading the scene file"),
    ]
    for scene, kw, what in cases:
        with pytest.raises(ValueError) as e:
            confluent.Simulation(scene, **kw)
        assert what in str(e.value), (what, str(e.value))
    with pytest.raises(TypeError, match="run.dt"):
        confluent.Simulation(**{"run.dt": [0.1]})
    with pytest.raises(TypeError, match="scene"):
        confluent.Simulation(12)


def test_views_are_read_only_and_live():
    sim = confluent.Simulation(**SMALL)
    theta = sim.theta
    with pytest.raises(ValueError):
        theta[0] = 1.0
    before = theta.copy()
    sim.step(3)
    assert not np.array_equal(before, theta)
    assert np.array_equal(theta, sim.theta)
    assert sim.positions.flags.owndata or sim.positions.base is not None


def test_host_force_moves_the_tissue():
    scene = {"tissue.cells": 64, "run.relax_steps": 0, "run.steps": 100, "motility.v0": 0.0, "disorder.kind": "none"}
    free, pushed = confluent.Simulation(scene), confluent.Simulation(scene)
    free.step(5)
    pushed.step(5)
    pushed.add_force(0.25, np.zeros(64))
    pushed.add_force(0.25, 0.0)  # summed with the first
    x0, x1 = free.positions.copy(), pushed.positions.copy()
    free.step()
    pushed.step()
    # Same step but for a push of 0.5 on every cell: a move of dt mu 0.5 more (up to
    # rounding, and the wrap).
    shift = (pushed.positions - x1) - (free.positions - x0)
    shift = (shift + 4.0) % 8.0 - 4.0
    assert np.allclose(shift[:, 0], 0.01 * 0.5, atol=1e-12)
    assert np.allclose(shift[:, 1], 0.0, atol=1e-12)
    # Only the next step: afterwards both move alike again.
    x0, x1 = free.positions.copy(), pushed.positions.copy()
    free.step()
    pushed.step()
    assert np.abs(((pushed.positions - x1) - (free.positions - x0) + 4) % 8 - 4).max() < 1e-3
    with pytest.raises(ValueError, match="fx has 3 values for 64 cells"):
        pushed.add_force([1.0, 2.0, 3.0], 0.0)
    with pytest.raises(ValueError, match=r"fy\[0\] = inf is not finite"):
        pushed.add_force(0.0, np.full(64, np.inf))


def test_set_p0():
    sim = confluent.Simulation({"tissue.cells": 64, "disorder.kind": "cell", "run.relax_steps": 0, "run.steps": 10})
    sim.set_p0(np.linspace(3.7, 3.9, 64))
    assert np.array_equal(sim.p0, np.linspace(3.7, 3.9, 64))
    sim.step(2)
    assert np.array_equal(sim.p0, np.linspace(3.7, 3.9, 64))
    with pytest.raises(ValueError, match="negative"):
        sim.set_p0(-1.0)
    substrate = confluent.Simulation(**SMALL)
    with pytest.raises(ValueError, match="substrate"):
        substrate.set_p0(3.8)


def test_observe_needs_the_observers():
    with pytest.raises(ValueError, match="observe.rigidity"):
        confluent.Simulation(**SMALL).observe()


def test_step_releases_the_gil():
    # Two simulations stepped on two threads finish, and give the bits of one
    # stepped alone (stepping shares nothing between simulations).
    sims = [confluent.Simulation(**SMALL) for _ in range(2)]
    threads = [threading.Thread(target=s.step, args=(50,)) for s in sims]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    alone = confluent.Simulation(**SMALL)
    alone.step(50)
    for s in sims:
        assert np.array_equal(bits(s.positions), bits(alone.positions))


def test_a_failing_step_is_a_runtime_error_not_a_crash():
    sim = confluent.Simulation({"tissue.cells": 64, "run.relax_steps": 0, "run.steps": 10, "disorder.kind": "none", "motility.v0": 0.0})
    sim.add_force(np.full(64, 1e6), 0.0)
    with pytest.raises(RuntimeError, match="moved by"):
        sim.step()
