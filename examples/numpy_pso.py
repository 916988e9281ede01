#!/usr/bin/env python3
"""The baseline `coordinator benchmark` is timed against: a synchronous ring PSO in
numpy with SPEC §5's benchmark column (Np 100, Ni 500, D 24, w 0.6, c1 = c2 = 2,
vmax 5.12, initial positions and velocities in ±5.12, ring neighbourhood i−1, i, i+1).

    python3 examples/numpy_pso.py [--runs 20] [--functions sphere,rastrigin]
                                  [--against target/release/coordinator]

Prints the wall time per run (ms) and the median best value of each function; with
--against, also those of `coordinator benchmark --jobs 1` on the same runs, timed
right after, and the ratio. It uses numpy's own generator, so its values are not
ours bit for bit, only the same algorithm.
"""
import argparse
import shutil
import statistics
import subprocess
import tempfile
import time

import numpy as np

FUNCTIONS = {
    "sphere": lambda x: (x * x).sum(axis=1),
    "rosenbrock": lambda x: (100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2).sum(axis=1),
    "rastrigin": lambda x: 10.0 * x.shape[1] + (x * x - 10.0 * np.cos(2.0 * np.pi * x)).sum(axis=1),
    "griewank": lambda x: 1.0 + (x * x / 4000.0).sum(axis=1)
    - np.cos(x / np.sqrt(np.arange(1, x.shape[1] + 1))).prod(axis=1),
}


def minimise(f, rng, np_=100, ni=500, dim=24, w=0.6, c1=2.0, c2=2.0, vmax=5.12, lim=5.12):
    x = rng.uniform(-lim, lim, (np_, dim))
    v = rng.uniform(-vmax, vmax, (np_, dim))
    pbest, pval = x.copy(), np.full(np_, np.inf)
    for _ in range(ni):
        val = f(x)
        better = val < pval
        pbest[better], pval[better] = x[better], val[better]
        ring = np.stack([np.roll(pval, 1), pval, np.roll(pval, -1)])
        pick = (np.arange(np_) + np.array([-1, 0, 1])[ring.argmin(axis=0)]) % np_
        r1, r2 = rng.random((np_, dim)), rng.random((np_, dim))
        v = np.clip(w * v + c1 * r1 * (pbest - x) + c2 * r2 * (pbest[pick] - x), -vmax, vmax)
        x = x + v
    return pval.min()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--functions", default=",".join(FUNCTIONS))
    ap.add_argument("--against", metavar="COORDINATOR", help="a coordinator binary to time on the same runs")
    args = ap.parse_args()
    names = args.functions.split(",")
    unknown = [n for n in names if n not in FUNCTIONS]
    if unknown:
        ap.error(f"unknown function(s) {', '.join(unknown)}; known: {', '.join(FUNCTIONS)}")
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    if args.against and not shutil.which(args.against):
        ap.error(f"--against {args.against}: no such executable (build it: cargo build --release -p coordinator)")
    for name in names:
        rng = np.random.default_rng(1)
        start = time.perf_counter()
        best = [minimise(FUNCTIONS[name], rng) for _ in range(args.runs)]
        ms = (time.perf_counter() - start) * 1000 / args.runs
        line = f"{name:10s} numpy {ms:7.2f} ms per run, median best {np.median(best):.3g}"
        if args.against:
            with tempfile.TemporaryDirectory() as out:
                cmd = [args.against, "benchmark", "--function", name, "--runs", str(args.runs), "--jobs", "1", "--out", out]
                start = time.perf_counter()
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                ours = (time.perf_counter() - start) * 1000 / args.runs
                with open(f"{out}/runs.csv") as f:
                    values = [float(row.split(",")[-1]) for row in f.read().splitlines()[1:]]
            line += f" | ours {ours:7.2f} ms, median best {statistics.median(values):.3g} | numpy/ours {ms / ours:4.2f}"
        print(line)


if __name__ == "__main__":
    main()
