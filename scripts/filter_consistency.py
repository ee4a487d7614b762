#!/usr/bin/env python3
"""The consistency table of the mission filter's variants (docs/MODEL-DECISIONS.md,
"Filter variants"): seeds × variants missions through the binary, one at a time, and per
variant the twins inside both 95% NEES intervals, the median pose and landmark NEES, the
share of measurements the gate rejected and the median landmark RMSE.

    scripts/filter_consistency.py [--bin target/release/ceslam] [--seeds 20] [--first-seed 1]
        [--variants ekf,iekf,fej,iekf-inflate,iekf-stacked,iekf-nonlinear,iekf-schmidt] [--steps-per-box 100] [--orbits 3]
        [--candidates 20] [--iterations 2] [--jobs 1] [--out DIR]

Every run is `ceslam run --backend cpu --threads 1 -q --json --seed S --orbits O
--candidates N --iterations I --set timing.steps_per_box=K --set filter.variant=V`; the
summaries are kept under DIR (a fresh temporary folder by default). `--jobs J` runs J missions
at a time (each on one thread); the table does not depend on it.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def run(args, variant, seed, out):
    folder = out / f"{variant}-seed{seed}"
    cmd = [
        args.bin, "run", "--backend", "cpu", "--threads", "1", "-q", "--json",
        "--seed", str(seed), "--orbits", str(args.orbits),
        "--candidates", str(args.candidates), "--iterations", str(args.iterations),
        "--set", f"timing.steps_per_box={args.steps_per_box}",
        "--set", f"filter.variant={variant}", "--out", str(folder),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr}")
    return json.loads(done.stdout)["summary"]


def row(variant, summaries):
    twins = [s[t] for s in summaries for t in ("controlled", "uncontrolled")]
    inf = float("inf")

    def num(v):
        return inf if v is None or isinstance(v, str) else v

    inside = sum(t["consistency"]["pose_inside"] and t["consistency"]["landmark_inside"] for t in twins)
    rejected = sum(t["gate_rejected"] for t in twins)
    total = rejected + sum(t["updates"] for t in twins)
    within = sum(t["gate_rejected"] <= 0.005 * (t["gate_rejected"] + t["updates"]) for t in twins)
    return (
        f"| {variant} | {inside} of {len(twins)} "
        f"| {statistics.median(num(t['pose_nees']) for t in twins):.3g} "
        f"| {statistics.median(num(t['landmark_nees']) for t in twins):.4g} "
        f"| {100 * rejected / max(total, 1):.2f}% ({within} of {len(twins)} twins ≤ 0.5%) "
        f"| {statistics.median(num(t['landmark_rmse']) for t in twins):.3g} |"
    )


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bin", default="target/release/ceslam")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument(
        "--variants", default="ekf,iekf,fej,iekf-inflate,iekf-stacked,iekf-nonlinear,iekf-schmidt"
    )
    p.add_argument("--steps-per-box", type=int, default=100)
    p.add_argument("--orbits", type=int, default=3)
    p.add_argument("--candidates", type=int, default=20)
    p.add_argument("--iterations", type=int, default=2)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="filter-consistency-"))
    out.mkdir(parents=True, exist_ok=True)
    last = args.first_seed + args.seeds - 1
    print(f"seeds {args.first_seed} to {last}, steps_per_box = {args.steps_per_box}, {args.orbits} "
          f"optimisation orbits, {args.candidates} candidates × {args.iterations} iterations; "
          f"run folders in {out}")
    print("| variant | twins inside both 95% intervals | median pose NEES (5 dof) "
          "| median landmark NEES | measurements gated | median landmark RMSE |")
    print("|---|---|---|---|---|---|")
    with ThreadPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        for variant in args.variants.split(","):
            seeds = range(args.first_seed, last + 1)
            summaries = list(pool.map(lambda seed: run(args, variant, seed, out), seeds))
            print(row(variant, summaries), flush=True)


if __name__ == "__main__":
    main()
