"""Evaluator.evaluate and minimise against the binary: the CE planner's own batches of the first
planned sector of `ceslam run`, drawn with SectorProblem.sample from the run's CE history and
scored by Evaluator.evaluate, give the sorted costs the binary wrote to ce_costs.csv, bit for
bit, for both costs and both rollout modes."""

import csv
import os
import subprocess

import numpy as np
import pytest

import ceslam
from conftest import SMALL, config_of, run_binary

COMBOS = [
    {"planner.cost": "tuo", "planner.rollout": "expected"},
    {"planner.cost": "tcm", "planner.rollout": "expected"},
    {"planner.cost": "tuo", "planner.rollout": "sampled", "planner.samples": 4},
    {"planner.cost": "tcm", "planner.rollout": "sampled", "planner.samples": 4},
]
IDS = ["tuo-expected", "tcm-expected", "tuo-sampled", "tcm-sampled"]


def binary_ce(folder):
    """ce_costs.csv and ce_history.csv of the run's first planned sector: {iteration: costs},
    {iteration: (mu, sigma)}."""
    with open(folder / "ce_costs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    first = rows[0]["sector"]
    costs = {}
    for r in rows:
        if r["sector"] == first:
            costs.setdefault(int(r["iteration"]), []).append(float(r["cost"]))
    return int(first), costs


@pytest.mark.parametrize("combo", COMBOS, ids=IDS)
def test_evaluate_and_minimise_equal_the_binary(ceslam_bin, tmp, combo):
    sets = {**SMALL, **combo}
    folder = run_binary(ceslam_bin, sets, tmp / "cli")
    sector, costs = binary_ce(folder)
    config = config_of(sets)
    problem = ceslam.SectorProblem(config)
    assert problem.sector == sector
    assert problem.cost == combo["planner.cost"] and problem.rollout == combo["planner.rollout"]
    evaluator = ceslam.Evaluator("cpu")
    plan = ceslam.minimise(problem, evaluator)
    h = plan.history
    assert list(h["iteration"]) == sorted(costs)
    for i in sorted(costs):
        assert list(h["sorted_costs"][i]) == costs[i], i
    # The planner's batches again, drawn and scored from Python.
    common = 0 if combo["planner.rollout"] == "sampled" else None
    for i in sorted(costs):
        if i == 0:
            batch = problem.sample(0)
        else:
            batch = problem.sample(i, mu=h["mu"][i - 1], sigma=h["sigma"][i - 1])
        assert batch.shape == (SMALL["planner.candidates"], problem.boxes)
        got = evaluator.evaluate(problem, batch, iteration=i, common=common)
        assert got.dtype == np.float64 and got.shape == (len(batch),)
        assert sorted(got.tolist()) == costs[i], i
    # And the plan's choice as the binary made it.
    with open(folder / "sectors.csv", newline="") as f:
        first = next(csv.DictReader(f))
    assert float(first["null_cost"]) == plan.null_cost
    assert float(first["ce_best"]) == plan.best_cost


def test_threads_and_precision_agree():
    problem = ceslam.SectorProblem(config_of(SMALL), seed=3)
    batch = problem.sample(0, candidates=64)
    one = ceslam.Evaluator("cpu", threads=1).evaluate(problem, batch)
    many = ceslam.Evaluator("cpu", threads=4).evaluate(problem, batch)
    assert one.tobytes() == many.tobytes()
    f32 = ceslam.Evaluator("cpu", precision="f32").evaluate(problem, batch)
    finite = np.isfinite(one)
    assert np.array_equal(finite, np.isfinite(f32))
    assert np.allclose(f32[finite], one[finite], rtol=1e-3)


@pytest.fixture(scope="module")
def small_problem():
    return ceslam.SectorProblem(config_of(SMALL))


def test_read_only_array_is_read_in_place(small_problem):
    p = small_problem
    batch = p.sample(0)
    ev = ceslam.Evaluator("cpu")
    expected = ev.evaluate(p, batch)
    batch.setflags(write=False)
    assert ev.evaluate(p, batch).tobytes() == expected.tobytes()
    # The input is not changed.
    assert np.array_equal(batch, p.sample(0))


def test_non_contiguous_and_wrong_arrays_are_refused(small_problem):
    p = small_problem
    ev = ceslam.Evaluator("cpu")
    wide = np.zeros((4, 2 * p.boxes))
    with pytest.raises(ValueError, match="C-contiguous"):
        ev.evaluate(p, wide[:, ::2])
    with pytest.raises(ValueError, match="C-contiguous"):
        ev.evaluate(p, np.asfortranarray(np.zeros((4, p.boxes))))
    with pytest.raises(TypeError, match="dtype float64"):
        ev.evaluate(p, np.zeros((4, p.boxes), dtype=np.float32))
    with pytest.raises(TypeError, match="NumPy array"):
        ev.evaluate(p, [[0.0] * p.boxes])
    with pytest.raises(TypeError, match="2 dimensions"):
        ev.evaluate(p, np.zeros(p.boxes))
    with pytest.raises(ValueError, match=f"shape \\(n, {p.boxes}\\)"):
        ev.evaluate(p, np.zeros((4, p.boxes + 1)))
    # A copy made as the message says is accepted, and scores as the contiguous original.
    strided = wide[:, ::2]
    assert ev.evaluate(p, np.ascontiguousarray(strided)).tobytes() == ev.evaluate(p, np.zeros((4, p.boxes))).tobytes()
    assert ev.evaluate(p, np.zeros((0, p.boxes))).shape == (0,)


def test_argument_errors(small_problem):
    p = small_problem
    with pytest.raises(ceslam.ConfigError, match="f64, f32"):
        ceslam.Evaluator("cpu", precision="f16")
    with pytest.raises(ceslam.ConfigError, match="auto, gpu, cpu"):
        ceslam.Evaluator("tpu")
    with pytest.raises(ceslam.ConfigError, match="6 to 11"):
        ceslam.SectorProblem(config_of(SMALL), sector=10_000)
    with pytest.raises(ceslam.ConfigError, match="iteration"):
        ceslam.Evaluator("cpu").evaluate(p, p.sample(0), iteration=1 << 20)
    with pytest.raises(ceslam.ConfigError, match="mu"):
        p.sample(1, mu=[0.0], sigma=[1.0])


def gpu_adapter(ceslam_bin):
    """The adapter `ceslam adapters` lists, or None."""
    out = subprocess.run([str(ceslam_bin), "adapters"], capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


@pytest.mark.parametrize("combo", COMBOS[:2], ids=IDS[:2])
def test_gpu_equals_cpu_f32_mirror(ceslam_bin, combo):
    """The GPU path against the CPU f32 mirror at the Rust tests' tolerance (relative 1e-4)."""
    try:
        gpu = ceslam.Evaluator("gpu")
    except ceslam.GpuError as e:
        if os.environ.get("CESLAM_REQUIRE_GPU") == "1":
            pytest.fail(f"CESLAM_REQUIRE_GPU=1 and no GPU: {e}")
        pytest.skip(f"no GPU adapter: {str(e)[:120]}")
    problem = ceslam.SectorProblem(config_of({**SMALL, **combo}))
    batch = problem.bench_batch(64)
    cpu = ceslam.Evaluator("cpu", precision="f32").evaluate(problem, batch)
    got = gpu.evaluate(problem, batch)
    assert np.array_equal(np.isfinite(cpu), np.isfinite(got))
    finite = np.isfinite(cpu)
    assert np.allclose(got[finite], cpu[finite], rtol=1e-4, atol=0), gpu.description
