"""Type stubs of the native module ``ceslam._ceslam`` (re-exported by ``ceslam``)."""

import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str
GIT_COMMIT: str

_Path = Union[str, "os.PathLike[str]"]
_Progress = Optional[Callable[[str, Dict[str, Any]], Any]]
_Value = Union[bool, int, float, str, Sequence[Union[int, float]]]

class CeslamError(RuntimeError):
    """A failure of ceslam's library that is none of the more specific errors."""

class ConfigError(ValueError):
    """A refused configuration or study spec key, value or file; names key, value and rule."""

class GpuError(RuntimeError):
    """The GPU path failed or no adapter can serve it."""

class StoreError(RuntimeError):
    """A study store that is damaged, foreign to its spec, or cannot be compared."""

class Config:
    """A validated ceslam configuration (the paper's scenario by default)."""

    def __init__(self) -> None: ...
    @staticmethod
    def from_toml(path: _Path) -> "Config":
        """Reads and validates a TOML file (as ``ceslam run -c FILE``)."""
    @staticmethod
    def from_toml_str(text: str, name: str = "<string>") -> "Config":
        """Parses and validates TOML text; ``name`` names it in errors."""
    def set(self, key: str, value: _Value) -> "Config":
        """Sets a dotted key with the checks of ``--set key=value``; returns self.
        A refused value raises ``ConfigError`` and changes nothing."""
    def get(self, key: str) -> Any:
        """The value of a dotted key."""
    def to_toml(self) -> str:
        """The configuration as a run folder's ``config.toml`` holds it."""
    def to_dict(self) -> Dict[str, Any]:
        """Every key, sections as nested dicts."""
    def copy(self) -> "Config": ...
    def __eq__(self, other: object) -> bool: ...

class SectorProblem:
    """One sector of the first optimisation orbit, after the recognition orbits."""

    def __init__(
        self, config: Optional[Config] = None, seed: Optional[int] = None, sector: Optional[int] = None
    ) -> None: ...
    @property
    def boxes(self) -> int:
        """The length of one profile."""
    @property
    def cost(self) -> str: ...
    @property
    def rollout(self) -> str: ...
    @property
    def samples(self) -> int: ...
    @property
    def seed(self) -> int: ...
    @property
    def sector(self) -> int:
        """The sector, numbered from the mission's start (recognition sectors counted), as in sectors.csv."""
    @property
    def landmarks(self) -> int:
        """Landmarks mapped at the sector's start."""
    @property
    def a_max(self) -> float:
        """The bound of every box's acceleration."""
    @property
    def config(self) -> Config: ...
    def sample(
        self,
        iteration: int = 0,
        mu: Optional[Sequence[float]] = None,
        sigma: Optional[Sequence[float]] = None,
        candidates: Optional[int] = None,
    ) -> npt.NDArray[np.float64]:
        """The CE planner's draws of an iteration, ``(candidates, boxes)``."""
    def bench_batch(self, batch: int = 1024) -> npt.NDArray[np.float64]:
        """``ceslam bench``'s batch for this configuration, ``(batch, boxes)``."""

class Evaluator:
    """A batch evaluator: ``"cpu"`` (``precision`` ``"f64"``/``"f32"``), ``"gpu"`` or ``"auto"``."""

    def __init__(self, kind: str = "cpu", precision: str = "f64", threads: int = 0) -> None: ...
    @property
    def description(self) -> str: ...
    def evaluate(
        self,
        problem: SectorProblem,
        profiles: npt.NDArray[np.float64],
        iteration: int = 0,
        common: Optional[int] = None,
    ) -> npt.NDArray[np.float64]:
        """Costs of an ``(n, boxes)`` C-contiguous float64 array, read in place (read-only
        arrays too); other dtypes, shapes and strided views raise ``TypeError``/``ValueError``."""

def run_native(
    config: Config,
    backend: str = "auto",
    threads: int = 0,
    precision: str = "f64",
    out: Optional[str] = None,
    progress: _Progress = None,
) -> Dict[str, Any]: ...
def minimise_native(
    problem: SectorProblem, evaluator: Optional[Evaluator] = None, progress: _Progress = None
) -> Dict[str, Any]: ...
def rust_evaluate_seconds(
    evaluator: Evaluator,
    problem: SectorProblem,
    profiles: npt.NDArray[np.float64],
    repeats: int = 10,
    iteration: int = 0,
    common: Optional[int] = None,
) -> List[float]:
    """Seconds of each of ``repeats`` Rust evaluator calls on ``profiles``, timed in Rust."""
def study_native(
    spec: str,
    out: str,
    resume: bool = False,
    jobs: int = 0,
    threads: int = 0,
    sets: List[str] = ...,
    progress: _Progress = None,
) -> Dict[str, Any]: ...
def read_store_native(path: str) -> Dict[str, Any]: ...
