#!/bin/bash
# Runs bidirnet's benchmarks and the PyTorch peers (../shared/peers) one after the other, on
# the same machine in the same minutes, then writes the comparison table (BENCHMARKS.md's).
# Run nothing else meanwhile: on 2 cores any other load skews both sides.
#
#   bash benchmarks/run.sh [OUT_DIR]        (default target/bench-run; ~10 min on 2 cores)
#
# Needs: cargo; python3 with torch for the peers (PEERS_PY, default /tmp/peers-venv/bin/python;
# set up as ../shared/peers/README.md says). Without torch the bidirnet side still runs and
# the table shows "not measured" for the peers.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-target/bench-run}
PEERS=${PEERS:-../shared/peers}
PY=${PEERS_PY:-/tmp/peers-venv/bin/python}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
cargo build --release --quiet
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
echo "== bidirnet office: peak memory and the localizer on 640x480 scenes"
/usr/bin/time -v "$BIN" office --out "$OUT/office" --quiet --threads 2 > "$OUT/office.txt" 2> "$OUT/office_time.txt"
"$BIN" synth --what scenes --scenes 50 --scene-size 640x480 --seed 7 --out "$OUT/scenes640"
"$BIN" localize-bench --model "$OUT/office/detector_model" --scenes "$OUT/scenes640" \
    --min-block 0.2 --max-block 0.6 --threshold 0.9 --max-blocks 2000 \
    --json "$OUT/localize640.json" --threads 2 --quiet > "$OUT/localize640.txt"
python3 benchmarks/summarize.py "$OUT" | tee "$OUT/table.md"
