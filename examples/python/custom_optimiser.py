"""A custom optimiser on one of ceslam's sector problems: a plain (mu, sigma) evolution
strategy written in NumPy that scores its candidates with ceslam's CPU evaluator
(Evaluator.evaluate), compared with ceslam's own CE planner on the same sector.

    python examples/python/custom_optimiser.py [--iterations 8] [--population 200]
"""

import argparse

import numpy as np

import ceslam


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    config = ceslam.Config().set("landmarks.count", 12).set("seed", args.seed)
    problem = ceslam.SectorProblem(config)
    evaluator = ceslam.Evaluator("cpu")
    print(problem, "|", evaluator.description)

    rng = np.random.default_rng(args.seed)
    a = problem.a_max
    mu = np.zeros(problem.boxes)
    sigma = np.full(problem.boxes, a / 2)
    best, best_cost = None, np.inf
    for it in range(args.iterations):
        # One C-contiguous float64 batch: read by ceslam in place, without a copy.
        batch = np.clip(mu + sigma * rng.standard_normal((args.population, problem.boxes)), -a, a)
        costs = evaluator.evaluate(problem, batch, iteration=it)
        order = np.argsort(costs)
        if costs[order[0]] < best_cost:
            best, best_cost = batch[order[0]].copy(), costs[order[0]]
        elite = batch[order[: max(2, args.population // 10)]]
        mu, sigma = elite.mean(axis=0), elite.std(axis=0) + 1e-4
        print(f"iteration {it}: best {costs[order[0]]:.4f}, median {np.median(costs):.4f}")

    null = evaluator.evaluate(problem, np.zeros((1, problem.boxes)))[0]
    plan = ceslam.minimise(problem, evaluator)
    print(f"custom ES best cost {best_cost:.4f}; null profile {null:.4f}")
    print(f"ceslam CE best cost {plan.best_cost:.4f} after {len(plan.history['iteration'])} iterations")


if __name__ == "__main__":
    main()
