"""ceslam from Python: EKF-SLAM around a non-cooperative target with the sensor's rotation
planned by the cross-entropy method, with NumPy arrays in and out.

- ``Config``: the configuration (``Config.from_toml(path)``, ``.set(key, value)`` with the
  checks of ``ceslam run --set``, ``.to_toml()``, ``.to_dict()``).
- ``run(config, ...) -> Run``: a mission and its uncontrolled twin; the run folder's tables
  as dicts of arrays, the summary as a dict; ``out=`` writes the run folder too.
- ``SectorProblem(config, seed, sector)`` and ``Evaluator(kind, precision)``:
  ``Evaluator.evaluate(problem, profiles)`` scores an ``(n, boxes)`` float64 array in place.
- ``minimise(problem, ...)``: the CE planner on one sector.
- ``study(spec, out, ...)`` and ``read_store(path)``: studies and their stores.

Long calls release the GIL and stop on Ctrl-C with ``KeyboardInterrupt`` (no half-written
run folder is left). Errors are ``ConfigError`` (a ``ValueError``), ``GpuError``,
``StoreError``, ``OSError`` for files and ``CeslamError`` otherwise, with the CLI's text.
"""

from __future__ import annotations

import json
from typing import Any, Callable, Dict, Optional, Union
import os

import numpy as np

from . import _ceslam
from ._ceslam import (
    CeslamError,
    Config,
    ConfigError,
    Evaluator,
    GpuError,
    SectorProblem,
    StoreError,
    __version__,
)

__all__ = [
    "CeslamError",
    "Config",
    "ConfigError",
    "Evaluator",
    "GpuError",
    "Plan",
    "Run",
    "SectorProblem",
    "Store",
    "StoreError",
    "Table",
    "minimise",
    "read_store",
    "run",
    "study",
    "__version__",
]

Progress = Optional[Callable[[str, Dict[str, Any]], Any]]
PathLike = Union[str, "os.PathLike[str]"]


class Table(dict):
    """One table: column name -> 1-D array (float64 for numbers, bool for true/false,
    str otherwise), in the file's column order."""

    def __init__(self, columns: Dict[str, Any]):
        super().__init__(
            (k, v if isinstance(v, np.ndarray) else np.asarray(v, dtype=str))
            for k, v in columns.items()
        )

    def to_pandas(self):
        """The table as a pandas DataFrame (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(dict(self))


def _tables(raw: Dict[str, Dict[str, Any]]) -> Dict[str, Table]:
    return {name: Table(cols) for name, cols in raw.items()}


class Run:
    """A mission's results: what its run folder holds, in memory.

    ``tables``: ``sectors``, ``ce_history``, ``ce_costs``, ``trajectory``, ``landmarks``,
    ``measurements`` (and ``replans`` under ``planner.replan = "box"``), each a ``Table``;
    ``summary`` and ``timing``: the dicts of ``summary.json`` and ``timing.json``;
    ``config``: the configuration run; ``folder``: the run folder written (``out=``) or None;
    ``files``: every file's text; ``evaluator``: the evaluator that scored the rollouts;
    ``note``: why ``backend="auto"`` used the CPU, or None."""

    def __init__(self, raw: Dict[str, Any], config: Config):
        self.files: Dict[str, str] = dict(raw["files"])
        self.tables: Dict[str, Table] = _tables(raw["tables"])
        self.summary: Dict[str, Any] = json.loads(self.files["summary.json"])
        self.timing: Dict[str, Any] = json.loads(self.files["timing.json"])
        self.config: Config = config
        self.folder: Optional[str] = raw["folder"]
        self.evaluator: str = raw["evaluator"]
        self.note: Optional[str] = raw["note"]

    def to_pandas(self, table: str):
        """One table as a pandas DataFrame (needs pandas)."""
        return self.tables[table].to_pandas()

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"Run(sectors_planned={s.get('sectors_planned')}, evaluator={self.evaluator!r}, "
            f"folder={self.folder!r})"
        )


def run(
    config: Optional[Config] = None,
    backend: str = "auto",
    threads: int = 0,
    out: Optional[PathLike] = None,
    precision: str = "f64",
    progress: Progress = None,
) -> Run:
    """Runs a mission and its uncontrolled twin as ``ceslam run`` does (same seeds, same
    numbers). ``backend``: ``"auto"`` (a hardware GPU if there is one), ``"gpu"`` or ``"cpu"``;
    ``threads``: CPU threads (0: one per core); ``precision``: the CPU path's ``"f64"`` or
    ``"f32"``; ``out``: also write the run folder there (it must not exist or be empty);
    ``progress``: ``callback(event, info)`` called with ``"sector_started"``,
    ``"ce_iteration"`` and ``"sector_done"`` (a callback that raises stops the run)."""
    config = Config() if config is None else config
    raw = _ceslam.run_native(
        config,
        backend=backend,
        threads=threads,
        precision=precision,
        out=None if out is None else os.fspath(out),
        progress=progress,
    )
    return Run(raw, config.copy())


class Plan:
    """A sector's plan by the CE method: ``plan`` (the profile to execute: the CE best if it
    beats the null profile, else zeros), ``used_ce``, ``best`` and ``best_cost`` (None and inf
    if nothing was feasible), ``null_cost``, ``predicted``, ``converged``, ``rollouts``,
    ``fresh`` (sampled mode: the CE best's and the null profile's costs on fresh paths, else
    None) and ``history``: arrays ``iteration``, ``best_cost``, ``threshold``, ``feasible``,
    ``elites`` (one per iteration), ``mu``, ``sigma`` (iterations x boxes) and
    ``sorted_costs`` (iterations x candidates, ascending)."""

    def __init__(self, raw: Dict[str, Any]):
        self.plan: np.ndarray = raw["plan"]
        self.used_ce: bool = raw["used_ce"]
        self.best: Optional[np.ndarray] = raw["best"]
        self.best_cost: float = raw["best_cost"]
        self.null_cost: float = raw["null_cost"]
        self.predicted: float = raw["predicted"]
        self.converged: bool = raw["converged"]
        self.rollouts: int = raw["rollouts"]
        self.fresh = raw["fresh"]
        self.history: Dict[str, np.ndarray] = dict(raw["history"])

    @property
    def cost(self) -> float:
        """The cost predicted for the profile to execute."""
        return self.predicted

    def __repr__(self) -> str:
        return (
            f"Plan(best_cost={self.best_cost}, null_cost={self.null_cost}, "
            f"used_ce={self.used_ce}, iterations={len(self.history['iteration'])})"
        )


def minimise(
    problem: SectorProblem,
    evaluator: Optional[Evaluator] = None,
    progress: Progress = None,
) -> Plan:
    """Plans one sector with the CE method as a mission does (the ``planner.*`` keys of the
    problem's configuration, the null profile as the fallback), scored by ``evaluator``
    (default: ``Evaluator("cpu")``). ``progress``: ``callback("ce_iteration", info)``."""
    return Plan(_ceslam.minimise_native(problem, evaluator=evaluator, progress=progress))


def study(
    spec_path: PathLike,
    out: PathLike,
    resume: bool = False,
    jobs: int = 0,
    threads: int = 0,
    sets: "tuple[str, ...] | list[str]" = (),
    progress: Progress = None,
) -> Dict[str, Any]:
    """Runs a study spec into the store ``out`` as ``ceslam study SPEC --out OUT`` does;
    ``resume=True`` continues a store there. Returns ``{"ran", "done", "part", "complete"}``.
    An interrupted study (Ctrl-C) keeps the runs it finished; resume it later."""
    return _ceslam.study_native(
        os.fspath(spec_path),
        os.fspath(out),
        resume=resume,
        jobs=jobs,
        threads=threads,
        sets=list(sets),
        progress=progress,
    )


class Store:
    """A study store's tables: ``runs`` and, where present, ``history``, ``costs``,
    ``distribution`` (sector studies), ``aggregate`` (a complete store) and ``compare`` (the
    paired comparison ``ceslam study compare`` wrote into the store), each a ``Table``;
    ``study``: the dict of ``study.json``."""

    def __init__(self, raw: Dict[str, Any], path: str):
        self.path = path
        self.study: Dict[str, Any] = json.loads(raw["study"])
        self.tables: Dict[str, Table] = _tables(raw["tables"])

    def to_pandas(self, table: str = "runs"):
        """One table as a pandas DataFrame (needs pandas)."""
        return self.tables[table].to_pandas()

    def __repr__(self) -> str:
        return f"Store({self.path!r}, tables={sorted(self.tables)})"


def read_store(path: PathLike) -> Store:
    """Reads a study store without changing it (``StoreError`` if it is damaged)."""
    path = os.fspath(path)
    return Store(_ceslam.read_store_native(path), path)
