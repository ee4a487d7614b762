#!/usr/bin/env python3
"""How Gaussian the filter's prediction stays over a stretch without landmarks
(docs/MODEL-DECISIONS.md, "Filter variants", "Where the remaining long-sector twins fail").

Over N steps without measurements the pose's position moves by the increments of MODEL.md §3,
`n δt (α cos φ, −2α sin φ, β cos φ)` at the heading before each step, while the heading's error
random-walks with the process noise. The filter propagates that linearly (`F P Fᵀ + Q`). This
script draws the heading's error (an initial error of σ0, then the per-step noise σ_w), forms
the position errors exactly and by the linearisation, and reports the NEES of the exact errors
against the linearised covariance over (position along j_H, position along the track, φ at the
end): 3 on average if the linear Gaussian were right.

    scripts/blind_stretch_prediction.py [--draws 4000] [--seed 1]
"""

import argparse

import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--draws", type=int, default=4000)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    alpha, beta, n = 14.6, 5.773, 0.38
    dt = 2 * np.pi / n / 3000  # steps_per_box = 100: 3,000 steps an orbit
    sigma_w = 0.005
    rng = np.random.default_rng(args.seed)
    m = args.draws
    c = np.sqrt(alpha**2 + beta**2) * n * dt  # the j_H increment's amplitude
    d = 2 * alpha * n * dt  # the track's
    print("| steps | φ at the start | σ0 of φ | NEES (3 dof): linear | exact, mean | exact, median | exact, 99th percentile |")
    print("|---|---|---|---|---|---|---|")
    for steps, phi0, sigma0 in [(3000, 0.0, 0.02), (3000, 1.0, 0.02), (1500, 2.0, 0.05),
                                (3000, 2.0, 0.1), (800, 2.0, 0.2), (800, 0.5, 0.3)]:
        phi = phi0 + np.arange(steps) * n * dt
        walk = np.cumsum(sigma_w * rng.standard_normal((m, steps)), axis=1)
        e = sigma0 * rng.standard_normal((m, 1)) + np.concatenate([np.zeros((m, 1)), walk[:, :-1]], axis=1)
        j_exact = c * (np.cos(phi + e) - np.cos(phi)).sum(1)
        j_linear = c * (-np.sin(phi) * e).sum(1)
        y_exact = -d * (np.sin(phi + e) - np.sin(phi)).sum(1)
        y_linear = -d * (np.cos(phi) * e).sum(1)
        phi_end = e[:, -1] + sigma_w * rng.standard_normal(m)
        linear = np.stack([j_linear, y_linear, phi_end], 1)
        exact = np.stack([j_exact, y_exact, phi_end], 1)
        inv = np.linalg.inv(np.cov(linear.T))
        nees_linear = np.einsum("ij,jk,ik->i", linear, inv, linear)
        nees_exact = np.einsum("ij,jk,ik->i", exact, inv, exact)
        print(f"| {steps} | {phi0} | {sigma0} | {nees_linear.mean():.2f} | {nees_exact.mean():.2f} "
              f"| {np.median(nees_exact):.2f} | {np.quantile(nees_exact, 0.99):.1f} |")


if __name__ == "__main__":
    main()
