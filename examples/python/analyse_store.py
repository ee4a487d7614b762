"""A notebook-style look at a study store: the runs and the aggregate as pandas DataFrames,
one metric per grid point with its spread over seeds, and a matplotlib figure of it.

    python examples/python/analyse_store.py [STORE] [--metric NAME] [--figure out.png]

Without STORE it runs a small study first (two seeds at four grid points of 6-landmark
missions, a few seconds) into a temporary folder. Needs pandas; the figure
needs matplotlib and is left out, saying so, when matplotlib is not installed.
"""

import argparse
import tempfile
from pathlib import Path

import ceslam

# A small mission study: candidates x elite fraction, two seeds each.
SPEC = """
kind = "mission"
seeds = 2
first_seed = 1
backend = "cpu"

[config]
landmarks.count = 6
planner.iterations = 3

[[sweep]]
key = "planner.candidates"
values = [20, 60]

[[sweep]]
key = "planner.elite_fraction"
values = [0.1, 0.3]
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", nargs="?", help="a study store (default: run a small study)")
    ap.add_argument("--metric", default=None, help="a runs.csv column (default: the first metric)")
    ap.add_argument("--figure", default="store.png", help="where to write the figure")
    args = ap.parse_args()

    store_dir = args.store
    if store_dir is None:
        tmp = Path(tempfile.mkdtemp(prefix="ceslam-store-"))
        spec, store_dir = tmp / "spec.toml", tmp / "store"
        spec.write_text(SPEC)
        print(f"running a small study into {store_dir} ...")
        ceslam.study(spec, store_dir)
    store = ceslam.read_store(store_dir)
    print(store)

    runs = store.to_pandas("runs")
    print(runs.head())
    axes = [a["key"] for a in store.study.get("axes", [])] or [
        c for c in runs.columns if "." in c
    ]
    metrics = [c for c in runs.select_dtypes("number").columns if c not in axes and c not in ("run_id", "grid", "seed", "wall_s")]
    metric = args.metric or metrics[0]
    if metric not in runs.columns:
        raise SystemExit(f"--metric {metric}: not a column of runs.csv; allowed: {', '.join(metrics)}")

    grouped = runs.groupby(axes)[metric] if axes else runs[metric]
    summary = grouped.agg(["mean", "std", "count"]) if axes else grouped.describe()
    print(f"\n{metric} by {', '.join(axes) or 'run'}:\n{summary}")
    if "aggregate" in store.tables:
        print("\naggregate.csv:", store.to_pandas("aggregate").shape)

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("\nmatplotlib is not installed: no figure (pip install matplotlib)")
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    if axes:
        s = summary.reset_index()
        labels = s[axes].astype(str).agg(", ".join, axis=1)
        ax.errorbar(range(len(s)), s["mean"], yerr=s["std"].fillna(0), fmt="o", capsize=3)
        ax.set_xticks(range(len(s)), labels, rotation=45, ha="right")
        ax.set_xlabel(", ".join(axes))
    else:
        ax.plot(runs[metric].to_numpy(), "o")
        ax.set_xlabel("run")
    ax.set_ylabel(metric)
    ax.set_title(f"{metric}: mean ± sd over seeds")
    fig.tight_layout()
    fig.savefig(args.figure, dpi=120)
    print(f"\nfigure: {args.figure}")


if __name__ == "__main__":
    main()
