#!/bin/bash
# Issue #23 in one run: bidirnet's CIFAR-10 command and its peers on the same photos, the same
# machine, one after the other (run nothing else meanwhile):
#   1. bidirnet train --config experiments/cifar10.toml (timed: its seconds are the budget);
#   2. the PyTorch CNN of benchmarks/cifar_peers.py trained for that many seconds;
#   3. scikit-learn's logistic regression on the pixels;
#   4. with --small: the same three with 200 training photos per class.
#
#   bash benchmarks/cifar10.sh TRAIN_DIR TEST_DIR [OUT_DIR] [--small]
#
# TRAIN_DIR / TEST_DIR: image folders (one sub-folder per class) or CIFAR-10 batch folders for
# bidirnet (the peers read image folders only). To choose settings without the test half,
# split ../shared/data/cifar10/train into two folders (for instance the first 4000 photos of
# each class and the last 1000). PEERS_PY: a Python with torch, scikit-learn, Pillow and
# threadpoolctl (default /tmp/peers-venv/bin/python). Writes OUT_DIR/summary.json.
set -euo pipefail
cd "$(dirname "$0")/.."
TRAIN=$1
TEST=$2
OUT=${3:-target/cifar10-run}
SMALL=${4:-}
PY=${PEERS_PY:-/tmp/peers-venv/bin/python}
mkdir -p "$OUT"
cargo build --release --quiet --bins
BIN=$PWD/target/release/bidirnet
lscpu | grep -E "Model name|^CPU\(s\)" > "$OUT/machine.txt" || true
run_bidirnet() { # name, extra options
    local name=$1; shift
    rm -rf "$OUT/$name"
    /usr/bin/time -v "$BIN" train --config experiments/cifar10.toml --data "$TRAIN" --test "$TEST" \
        --out "$OUT/$name" --threads 2 "$@" > "$OUT/$name.txt" 2> "$OUT/$name.time.txt"
}
peer() { # name, then the peer's options
    local name=$1; shift
    if "$PY" -c "import torch, sklearn, PIL" 2>/dev/null; then
        "$PY" benchmarks/cifar_peers.py --train "$TRAIN" --test "$TEST" --threads 2 "$@" \
            > "$OUT/$name.json" || echo "peer $name failed" >&2
    else
        echo "no torch/scikit-learn at $PY: peer $name not measured" >&2
        echo '{}' > "$OUT/$name.json"
    fi
}
seconds() { "$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['seconds']['total'])" "$1"; }
echo "== bidirnet (full)"; run_bidirnet bidirnet
BUDGET=$(seconds "$OUT/bidirnet/report.json")
echo "== PyTorch CNN, ${BUDGET} s"; peer cnn --system cnn --budget "$BUDGET"
echo "== logistic regression"; peer logreg --system logreg
if [ "$SMALL" = "--small" ]; then
    echo "== bidirnet, 200 per class"; run_bidirnet bidirnet_small --train-per-class 200
    SB=$(seconds "$OUT/bidirnet_small/report.json")
    echo "== PyTorch CNN, 200 per class, ${SB} s"; peer cnn_small --system cnn --per-class 200 --budget "$SB"
    echo "== logistic regression, 200 per class"; peer logreg_small --system logreg --per-class 200
fi
"$PY" - "$OUT" <<'EOF'
import json, os, sys
out = sys.argv[1]
rows = {}
for name in sorted(os.listdir(out)):
    path = os.path.join(out, name)
    if os.path.isdir(path) and os.path.exists(os.path.join(path, "report.json")):
        r = json.load(open(os.path.join(path, "report.json")))
        rows[name] = {"accuracy": r["test"]["accuracy"], "seconds": r["seconds"]["total"],
                      "peak_memory_bytes": r.get("peak_memory_bytes"),
                      "train_examples": r["train_examples"]}
    elif name.endswith(".json") and name != "summary.json":
        rows[name[:-5]] = json.load(open(path))
json.dump(rows, open(os.path.join(out, "summary.json"), "w"), indent=1)
for k, v in rows.items():
    print(f"{k:18} accuracy {v.get('accuracy', 'n/a')}  seconds {v.get('seconds', 'n/a')}")
EOF
