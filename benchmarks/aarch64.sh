#!/usr/bin/env bash
# Cross-builds bidirnet for aarch64-unknown-linux-gnu (the portable kernel path) and runs the
# kernel tests under qemu user emulation, golden GEMM sha256s included
# (src/kernels/gemm/golden.rs, tests/golden/gemm.sha256, shared with x86-64).
#
# Needs: rustup target add aarch64-unknown-linux-gnu; apt-get install qemu-user
# gcc-aarch64-linux-gnu libc6-dev-arm64-cross. Extra arguments go to the test binary, e.g.
# `bash benchmarks/aarch64.sh --test-threads 1`.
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
