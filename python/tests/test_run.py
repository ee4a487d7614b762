"""ceslam.run against `ceslam run`: the same tables, summary and folder, bit for bit."""

import csv
import json
import math
import threading
import time

import numpy as np
import pytest

import ceslam
from conftest import SMALL, config_of, run_binary


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def same_column(array, fields):
    """Whether a column equals the CSV's fields exactly (numbers bit for bit, NaN as NaN)."""
    assert len(array) == len(fields)
    if array.dtype == np.float64:
        for a, s in zip(array, fields):
            b = float(s)
            if not ((math.isnan(a) and math.isnan(b)) or a == b):
                return False
        return True
    if array.dtype == np.bool_:
        return [("true" if v else "false") for v in array] == fields
    return list(array) == fields


def without_commit(summary):
    """summary.json without the build's commit (the binary may be built from another commit
    of the same code than the wheel; everything else must be equal)."""
    return {k: v for k, v in summary.items() if k != "git_commit"}


@pytest.mark.parametrize(
    "extra",
    [{}, {"planner.cost": "tcm", "planner.rollout": "sampled", "planner.samples": 4}],
    ids=["tuo-expected", "tcm-sampled"],
)
def test_tables_equal_the_binary_run_folder(ceslam_bin, tmp, extra):
    sets = {**SMALL, **extra}
    folder = run_binary(ceslam_bin, sets, tmp / "cli")
    r = ceslam.run(config_of(sets), backend="cpu")
    assert r.folder is None
    csvs = sorted(p.stem for p in folder.glob("*.csv"))
    assert sorted(r.tables) == csvs
    for name in csvs:
        header, rows = read_csv(folder / f"{name}.csv")
        table = r.tables[name]
        assert list(table) == header, name
        for i, col in enumerate(header):
            assert same_column(table[col], [row[i] for row in rows]), (name, col)
        # The file's text too, as the binary wrote it.
        assert r.files[f"{name}.csv"] == (folder / f"{name}.csv").read_text()
    assert without_commit(r.summary) == without_commit(json.loads((folder / "summary.json").read_text()))
    assert r.files["config.toml"] == (folder / "config.toml").read_text()
    assert r.summary["sectors_planned"] == 6


def test_out_writes_the_run_folder(ceslam_bin, tmp):
    folder = run_binary(ceslam_bin, SMALL, tmp / "cli")
    r = ceslam.run(config_of(SMALL), backend="cpu", out=tmp / "py")
    assert r.folder == str(tmp / "py")
    names = sorted(p.name for p in folder.iterdir())
    assert sorted(p.name for p in (tmp / "py").iterdir()) == names
    for name in names:
        if name == "summary.json":
            py, cli = (json.loads((d / name).read_text()) for d in (tmp / "py", folder))
            assert without_commit(py) == without_commit(cli)
        elif name != "timing.json":
            assert (tmp / "py" / name).read_bytes() == (folder / name).read_bytes(), name
    assert not (tmp / "py.partial").exists() and not (tmp / "py.lock").exists()
    # A folder that holds something is refused, as by the CLI, and left as it is.
    with pytest.raises(FileExistsError, match="does not exist yet or is empty"):
        ceslam.run(config_of(SMALL), backend="cpu", out=tmp / "py")
    assert sorted(p.name for p in (tmp / "py").iterdir()) == names


def test_to_pandas():
    pd = pytest.importorskip("pandas")
    r = ceslam.run(config_of(SMALL), backend="cpu")
    df = r.to_pandas("sectors")
    assert isinstance(df, pd.DataFrame)
    assert len(df) == r.summary["sectors_planned"]


def test_progress_callback_and_its_exception():
    events = []
    ceslam.run(config_of(SMALL), backend="cpu", progress=lambda e, info: events.append((e, info)))
    kinds = [e for e, _ in events]
    assert kinds.count("sector_started") == 6 and kinds.count("sector_done") == 6
    assert kinds.count("ce_iteration") >= 6
    assert events[0] == ("sector_started", {"index": 0, "total": 6})

    def boom(event, info):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        ceslam.run(config_of(SMALL), backend="cpu", progress=boom)


def test_gil_is_released_during_a_run():
    """Another Python thread keeps running while a mission runs."""
    ticks = []
    stop = threading.Event()

    def ticker():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.005)

    config = config_of({**SMALL, "planner.candidates": 2000, "planner.iterations": 8})
    t = threading.Thread(target=ticker)
    t.start()
    start = time.perf_counter()
    ceslam.run(config, backend="cpu", threads=1)
    elapsed = time.perf_counter() - start
    stop.set()
    t.join()
    during = [x for x in ticks if start < x < start + elapsed]
    assert elapsed > 0.1, "the run is too short to tell"
    # With the GIL held the ticker would not tick at all during the run.
    assert len(during) >= 0.3 * elapsed / 0.005, (len(during), elapsed)


def test_bad_backend_names_the_allowed_ones():
    with pytest.raises(ceslam.ConfigError, match="auto, gpu, cpu"):
        ceslam.run(config_of(SMALL), backend="tpu")
