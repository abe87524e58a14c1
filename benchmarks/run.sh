#!/bin/bash
# Runs bidirnet's benchmarks and the PyTorch peers (../shared/peers) one after the other, on
# the same machine in the same minutes, then writes the comparison table (BENCHMARKS.md's).
# Run nothing else meanwhile: on 2 cores any other load skews both sides.
#
#   bash benchmarks/run.sh [OUT_DIR]        (default target/bench-run; ~10 min on 2 cores)
#
# Needs: cargo; python3 with torch for the peers: PEERS_PY=/path/to/python, or by default the
# first of /work/peers-venv/bin/python and /tmp/peers-venv/bin/python that exists (set up as
# ../shared/peers/README.md says). Without torch the bidirnet side still runs and the table
# shows "not measured" for the peers. PyTorch runs in f32 and in bf16 (the roofline with bf16
# tensors, the rest under torch.autocast: benchmarks/torch_autocast.py); bidirnet in f32,
# bf16 and bf16x3 (`bench --precision`, AMX; f32 on a machine without it); the machine's f32
# FMA and AMX peaks come from `examples/gemm_bench.rs` in the same run.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-target/bench-run}
PEERS=${PEERS:-../shared/peers}
PY=${PEERS_PY:-}
if [ -z "$PY" ]; then
    for p in /work/peers-venv/bin/python /tmp/peers-venv/bin/python; do
        if [ -x "$p" ]; then PY=$p; break; fi
    done
fi
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
# One build for both: the example's dev-dependencies change the feature set, so two
# separate builds would each rebuild the binary.
cargo build --release --quiet --bins --example gemm_bench
BIN=$PWD/target/release/bidirnet
peer() { # name, then the peer command; its output goes to $OUT/name.txt
    local name=$1; shift
    if [ -x "$PY" ] && "$PY" -c "import torch" 2>/dev/null && [ -d "$PEERS" ]; then
        (cd "$PEERS" && "$PY" "$@") > "$OUT/$name.txt" 2>&1 || echo "peer $name failed" >&2
    else
        echo "no torch at $PY: peer $name not measured" | tee "$OUT/$name.txt" >&2
    fi
}
lscpu | grep -E "Model name|^CPU\(s\)|L2|L3" > "$OUT/machine.txt" || true
echo "== bidirnet bench, 2 threads";   "$BIN" bench --threads 2 --json "$OUT/bidirnet_t2.json"
echo "== torch GEMM roofline";         peer torch_roofline gemm_roofline.py --lib torch --threads 2
echo "== torch loss+grad, inference";  peer torch_grad sae_torch.py --threads 2 --part grad,infer --reps 5
echo "== bidirnet bench, 1 thread";    "$BIN" bench --threads 1 --only ae_loss_grad,infer_1000_blocks --json "$OUT/bidirnet_t1.json"
echo "== torch L-BFGS (m = 10)";       peer torch_lbfgs sae_torch.py --threads 2 --part lbfgs --hist 10 --reps 1
echo "== torch whole stack";           peer torch_stack sae_torch.py --threads 2 --part stack --iters 50 --hist 10 --reps 1
echo "== torch conv features";         peer torch_conv "$PWD/benchmarks/conv_torch.py" --threads 2 --reps 10
echo "== peaks and GEMM 2048^3 (f32, bf16, bf16x3)"
GEMM_BENCH_ONLY=2048 target/release/examples/gemm_bench 2 3 > "$OUT/gemm_peaks.txt"
for p in bf16 bf16x3; do
    echo "== bidirnet bench --precision $p"
    "$BIN" bench --threads 2 --precision $p --only gemm_2048,ae_loss_grad,finetune_loss_grad,office \
        --json "$OUT/bidirnet_t2_$p.json"
done
AC=$PWD/benchmarks/torch_autocast.py
echo "== torch bf16 roofline";          peer torch_roofline_bf16 gemm_roofline.py --lib torch --threads 2 --dtype bfloat16
echo "== torch autocast loss+grad, inference"; peer torch_grad_bf16 "$AC" sae_torch.py --threads 2 --part grad,infer --reps 5
echo "== torch autocast whole stack";   peer torch_stack_bf16 "$AC" sae_torch.py --threads 2 --part stack --iters 50 --hist 10 --reps 1
echo "== bidirnet office: peak memory and the localizer on 640x480 scenes"
/usr/bin/time -v "$BIN" office --out "$OUT/office" --quiet --threads 2 > "$OUT/office.txt" 2> "$OUT/office_time.txt"
"$BIN" synth --what scenes --scenes 50 --scene-size 640x480 --seed 7 --out "$OUT/scenes640"
"$BIN" localize-bench --model "$OUT/office/detector_model" --scenes "$OUT/scenes640" \
    --min-block 0.2 --max-block 0.6 --threshold 0.9 --max-blocks 2000 \
    --json "$OUT/localize640.json" --threads 2 --quiet > "$OUT/localize640.txt"
python3 benchmarks/summarize.py "$OUT" | tee "$OUT/table.md"
