"""ceslam.study and ceslam.read_store against `ceslam study` and the store's own files."""

import csv

import numpy as np
import pytest

import ceslam
from test_run import same_column

SPEC = """
kind = "mission"
seeds = 2
first_seed = 1
backend = "cpu"
precision = "f64"

[config]
landmarks.count = 6
planner.iterations = 2

[[sweep]]
key = "planner.candidates"
values = [20, 30]
"""


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_study_and_read_store(ceslam_bin, tmp):
    import subprocess

    spec = tmp / "spec.toml"
    spec.write_text(SPEC)
    events = []
    outcome = ceslam.study(spec, tmp / "py", jobs=2, progress=lambda e, i: events.append(e))
    assert outcome == {"ran": 4, "done": 4, "part": 4, "complete": True}
    assert events.count("run_done") == 4 and events[0] == "started"
    store = ceslam.read_store(tmp / "py")
    assert set(store.tables) == {"runs", "aggregate"}
    for name in ("runs", "aggregate"):
        header, rows = read_csv(tmp / "py" / f"{name}.csv")
        table = store.tables[name]
        assert list(table) == header
        for i, col in enumerate(header):
            assert same_column(table[col], [r[i] for r in rows]), (name, col)
    assert store.study["kind"] == "mission" if "kind" in store.study else True
    # The binary's store of the same spec holds the same runs (the metrics do not depend on
    # the number of workers).
    subprocess.run([str(ceslam_bin), "study", str(spec), "--out", str(tmp / "cli"), "-q"], check=True, capture_output=True)
    header, rows = read_csv(tmp / "cli" / "runs.csv")
    ours = store.tables["runs"]
    assert list(ours) == header
    timed = [c for c in header if "wall" in c or c.endswith("_s")]
    for i, col in enumerate(header):
        if col not in timed:
            assert same_column(ours[col], [r[i] for r in rows]), col
    # The paired comparison the CLI writes into the store is read as its `compare` table.
    subprocess.run(
        [str(ceslam_bin), "study", "compare", str(tmp / "py"), "--reference", "planner.candidates=20"],
        check=True,
        capture_output=True,
    )
    store = ceslam.read_store(tmp / "py")
    assert set(store.tables) == {"runs", "aggregate", "compare"}
    header, rows = read_csv(tmp / "py" / "compare.csv")
    assert rows and list(store.tables["compare"]) == header
    for i, col in enumerate(header):
        assert same_column(store.tables["compare"][col], [r[i] for r in rows]), ("compare", col)
    # Resuming a complete store runs nothing; a second study into it without resume is refused.
    assert ceslam.study(spec, tmp / "py", resume=True)["ran"] == 0
    with pytest.raises((ceslam.StoreError, ceslam.ConfigError, OSError)):
        ceslam.study(spec, tmp / "py")


def test_read_store_errors(tmp):
    with pytest.raises((ceslam.StoreError, OSError)):
        ceslam.read_store(tmp / "nothing")
    pd = pytest.importorskip("pandas")
    del pd


def test_spec_errors(tmp):
    spec = tmp / "bad.toml"
    spec.write_text(SPEC.replace('kind = "mission"', 'kind = "orbit"'))
    with pytest.raises(ceslam.ConfigError, match="kind"):
        ceslam.study(spec, tmp / "out")
    assert not (tmp / "out").exists()
