"""Shared fixtures: the `ceslam` binary the package is checked against, and a small mission
configuration that runs in well under a second."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# A mission small enough for many runs in a test: 6 landmarks, 20 candidates, 2 CE iterations.
SMALL = {
    "landmarks.count": 6,
    "planner.candidates": 20,
    "planner.iterations": 2,
}


def binary_path() -> Path:
    """The binary: $CESLAM_BIN, else target/release/ceslam under $CARGO_TARGET_DIR or the repo."""
    if os.environ.get("CESLAM_BIN"):
        return Path(os.environ["CESLAM_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "release" / "ceslam"


@pytest.fixture(scope="session")
def ceslam_bin() -> Path:
    path = binary_path()
    if not path.exists():
        pytest.fail(f"no ceslam binary at {path}: run `cargo build --release` (or set CESLAM_BIN)")
    return path


def sets_args(sets: dict) -> list:
    """`--set key=value` arguments for the binary (values written as `Config.set` writes them)."""
    out = []
    for k, v in sets.items():
        text = ("true" if v else "false") if isinstance(v, bool) else (v if isinstance(v, str) else repr(v))
        out += ["--set", f"{k}={text}"]
    return out


def config_of(sets: dict):
    import ceslam

    c = ceslam.Config()
    for k, v in sets.items():
        c.set(k, v)
    return c


def run_binary(ceslam_bin: Path, sets: dict, out: Path, *extra: str) -> Path:
    """`ceslam run --backend cpu -q --out OUT --set ...`; returns the run folder."""
    cmd = [str(ceslam_bin), "run", "--backend", "cpu", "-q", "--out", str(out), *sets_args(sets), *extra]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


def cli_error(ceslam_bin: Path, *args: str) -> str:
    """The message the binary prints for a refused command (after `error: `)."""
    p = subprocess.run([str(ceslam_bin), *args], capture_output=True, text=True)
    assert p.returncode != 0, p.stdout
    text = p.stderr.strip()
    assert text.startswith("error: "), p.stderr
    return text[len("error: "):]


@pytest.fixture
def tmp(tmp_path: Path) -> Path:
    yield tmp_path
    shutil.rmtree(tmp_path, ignore_errors=True)
