#!/usr/bin/env bash
# The README's test command: every Rust test, the Python package built and its pytest suite,
# then the notebooks executed headless on the results of `bidirnet reproduce --quick` (a cell
# error fails the run).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release

# Notebooks: a private virtual environment with the pinned requirements.
venv="${BIDIRNET_VENV:-target/nbvenv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r notebooks/requirements.txt
"$venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-test.txt

# The Python package (python/, PyO3 + maturin), built in release mode into target/ beside the
# CLI (the library's compiled dependencies are shared), then its tests.
PATH="$PWD/$venv/bin:$PATH" CARGO_TARGET_DIR="$PWD/target" "$venv/bin/pip" install --quiet --disable-pip-version-check \
  --no-build-isolation ./python
BIDIRNET_BIN="$PWD/target/release/bidirnet" "$venv/bin/python" -m pytest -q python/tests
results="target/ci-results"
rm -rf "$results"
./target/release/bidirnet reproduce --quick --quiet --out "$results" > /dev/null
# The kernels' own start-up and shut-down chatter ("[IPKernelApp] WARNING ...") is dropped.
BIDIRNET_RESULTS="$PWD/$results" BIDIRNET_BIN="$PWD/target/release/bidirnet" \
  "$venv/bin/python" notebooks/run_all.py 2>&1 | grep -v '^\[IPKernelApp\]'

