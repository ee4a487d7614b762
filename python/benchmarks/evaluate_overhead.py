"""The Python call overhead of Evaluator.evaluate: the same batch scored by the Rust evaluator
timed inside Rust (ceslam._ceslam.rust_evaluate_seconds: the call `evaluate` makes, with no
Python in the loop) and by `evaluate` timed from Python (time.perf_counter around the call:
argument checks, the array borrow, releasing and taking back the GIL, the result array).
Rounds alternate between the two so that both see the same machine; the median and the best
of all calls are printed.

    python python/benchmarks/evaluate_overhead.py [--batch 1024] [--cost tuo] [--rollout expected]
"""

import argparse
import statistics
import time

import ceslam
from ceslam import _ceslam


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--cost", default="tuo")
    ap.add_argument("--rollout", default="expected")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--calls", type=int, default=20, help="calls per round")
    args = ap.parse_args()

    config = ceslam.Config().set("planner.cost", args.cost).set("planner.rollout", args.rollout)
    problem = ceslam.SectorProblem(config)
    batch = problem.bench_batch(args.batch)
    ev = ceslam.Evaluator("cpu", threads=args.threads)
    print(problem, "|", ev.description, "| batch", batch.shape)
    # Warm up both paths (thread pool, caches).
    _ceslam.rust_evaluate_seconds(ev, problem, batch, repeats=args.calls)
    for _ in range(args.calls):
        ev.evaluate(problem, batch)
    rust, py = [], []
    for _ in range(args.rounds):
        rust += _ceslam.rust_evaluate_seconds(ev, problem, batch, repeats=args.calls)
        for _ in range(args.calls):
            t = time.perf_counter()
            ev.evaluate(problem, batch)
            py.append(time.perf_counter() - t)
    for name, f in [("median", statistics.median), ("best", min)]:
        r, p = f(rust), f(py)
        print(
            f"{name}: rust {r * 1e6:.1f} µs, python {p * 1e6:.1f} µs per batch; "
            f"overhead {(p - r) * 1e6:.1f} µs per batch, {(p - r) / args.batch * 1e9:.1f} ns "
            f"per candidate, {100 * (p - r) / r:+.2f} %"
        )


if __name__ == "__main__":
    main()
