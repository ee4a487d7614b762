#!/usr/bin/env bash
# The Python package's checks: a virtual environment with maturin, numpy, pytest and pandas;
# the wheel built (release, in the project's cargo target dir, so that the ceslam crate's
# release build is shared with `cargo test --release`) and installed; clippy on the binding;
# the pytest suite in python/tests/, which checks the package's numbers against the binary.
set -euo pipefail
cd "$(dirname "$0")/../.."

target="${CARGO_TARGET_DIR:-$PWD/target}"
export CARGO_TARGET_DIR="$target"
venv="${CESLAM_PY_VENV:-$target/python-venv}"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check \
  "maturin>=1.5,<2" numpy pytest pandas

# The binary the tests compare with, from the same target dir.
cargo build --release --quiet
cargo clippy --quiet -p ceslam-python -- -D warnings

# Build the wheel and install it (not `maturin develop`: the installed wheel is what a user
# gets from the README's command).
wheels="$target/wheels"
rm -rf "$wheels"
"$venv/bin/maturin" build --release --quiet -m python/Cargo.toml --out "$wheels" \
  --interpreter "$venv/bin/python"
"$venv/bin/python" -m pip install -q --disable-pip-version-check --force-reinstall --no-deps \
  "$wheels"/ceslam-*.whl

# Run from outside the source tree, so that `import ceslam` is the installed wheel.
cd python/tests
CESLAM_BIN="$target/release/ceslam" "$venv/bin/python" -m pytest -q -p no:cacheprovider -rs .
