#!/usr/bin/env bash
# The README's test command: every Rust test, the Python package built and its pytest suite,
# then the notebooks executed headless on the results of `bidirnet reproduce --quick` (a cell
# error fails the run).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release

# Notebooks: a private virtual environment with the pinned requirements (and maturin, which
# builds the Python package's wheel).
venv="${BIDIRNET_VENV:-target/nbvenv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r notebooks/requirements.txt
"$venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-build.txt

# The Python package (python/, PyO3 + maturin): one stripped abi3 wheel, built once in
# release mode into target/ beside the CLI (the library's compiled dependencies are shared),
# by maturin's own command: it never fetches a Rust toolchain (only pip's build through
# maturin's backend would, without cargo; MATURIN_NO_INSTALL_RUST forbids that too).
export MATURIN_NO_INSTALL_RUST=1
rm -rf target/wheels
CARGO_TARGET_DIR="$PWD/target" "$venv/bin/maturin" build --release --strip \
  --manifest-path python/Cargo.toml --out target/wheels
wheel=$(ls target/wheels/bidirnet-*.whl)
# Its tests run against the wheel installed into a fresh virtual environment (no Rust needed
# there), as a user installs it; the notebooks' environment gets the same wheel.
pyvenv=target/wheel-venv
rm -rf "$pyvenv"
python3 -m venv "$pyvenv"
"$pyvenv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-test.txt "$wheel"
"$venv/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel"
"$pyvenv/bin/python" -c 'import bidirnet, sys; sys.exit("bidirnet not imported from the wheel: " + bidirnet.__file__ if "site-packages" not in bidirnet.__file__ else 0)'
BIDIRNET_BIN="$PWD/target/release/bidirnet" "$pyvenv/bin/python" -m pytest -q python/tests
results="target/ci-results"
rm -rf "$results"
./target/release/bidirnet reproduce --quick --quiet --out "$results" > /dev/null
# The kernels' own start-up and shut-down chatter ("[IPKernelApp] WARNING ...") is dropped.
BIDIRNET_RESULTS="$PWD/$results" BIDIRNET_BIN="$PWD/target/release/bidirnet" \
  "$venv/bin/python" notebooks/run_all.py 2>&1 | grep -v '^\[IPKernelApp\]'

