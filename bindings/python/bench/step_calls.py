"""Steps a tissue of N = 1024 (default scene) in one call or in many, for counting
instructions with valgrind (exact and repeatable, unlike times on a shared machine):

    valgrind --tool=callgrind python bindings/python/bench/step_calls.py none 200
    valgrind --tool=callgrind python bindings/python/bench/step_calls.py one 200
    valgrind --tool=callgrind python bindings/python/bench/step_calls.py many 200

`none` relaxes (1000 steps) and stops; `one` then takes K steps in one step(K)
call; `many` takes them in K step(1) calls. (one - none) / K is the cost of a
step, (many - one) / K the binding's cost per call.
"""

import sys

import confluent

mode, k = sys.argv[1], int(sys.argv[2])
sim = confluent.Simulation(**{"tissue.cells": 1024, "run.relax_steps": 1000, "run.steps": 10_000_000})
sim.step(1000)
if mode == "one":
    sim.step(k)
elif mode == "many":
    for _ in range(k):
        sim.step(1)
