#!/usr/bin/env bash
# Cross-builds bidirnet for aarch64-unknown-linux-gnu (the portable kernel path) and runs the
# kernel tests under qemu user emulation, golden GEMM sha256s included
# (src/kernels/gemm/golden.rs, tests/golden/gemm.sha256, shared with x86-64).
#
# Needs: rustup target add aarch64-unknown-linux-gnu; apt-get install qemu-user
# gcc-aarch64-linux-gnu libc6-dev-arm64-cross. Extra arguments go to the test binary, e.g.
# `bash benchmarks/aarch64.sh --test-threads 1`. With MODELS=1 it also runs the quick poc,
# office and conv runs of tests/golden.rs under qemu (about 2 minutes each on the 2-core
# development machine) and compares their models with tests/golden/quick_models.sha256.
set -euo pipefail
cd "$(dirname "$0")/.."

TARGET=aarch64-unknown-linux-gnu
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=${CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER:-aarch64-linux-gnu-gcc}
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=${CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER:-qemu-aarch64 -L /usr/aarch64-linux-gnu}

for tool in "${CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER}" qemu-aarch64; do
    command -v "$tool" >/dev/null || { echo "aarch64.sh: $tool not found (see the header)" >&2; exit 2; }
done

echo "== cross build (release, $TARGET)"
cargo build --release --target "$TARGET" --bin bidirnet
echo "== kernel tests under qemu-aarch64"
cargo test --release --target "$TARGET" --lib kernels:: -- "$@"

[ "${MODELS:-0}" = 1 ] || exit 0
BIN="target/$TARGET/release/bidirnet"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
run() { # name, then the run's arguments
    local name=$1; shift
    echo "== $name under qemu-aarch64: bidirnet $*"
    $CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER "$BIN" "$@" --quiet --out "$OUT/$name" >/dev/null
}
run poc poc --test 1 --quick
run office office --quick
run office_conv office --quick --features conv
echo "== models against tests/golden/quick_models.sha256"
(cd "$OUT" && find . -name model.safetensors | sed 's|^\./||' | sort | xargs sha256sum) > "$OUT/got.sha256"
grep -v '^#' tests/golden/quick_models.sha256 | sort -k2 > "$OUT/want.sha256"
sort -k2 "$OUT/got.sha256" | diff "$OUT/want.sha256" - && echo "same sha256s as the golden file"
