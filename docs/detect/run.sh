#!/usr/bin/env bash
# The localizer on real photos with boxes (issue #14; not a test): a detector for chair /
# couch / dining_table trained the thesis' way on the IKEA product photos (plus "background":
# the IKEA rooms whose item lists name no seat and no table, as docs/ikea-rooms/run.sh), once
# on pixels (dense) and once on convolutional features (--features conv), then scored with
# localize-bench on the val2017 halves of ../shared/data/real-boxes (COCO's "dining table"
# matches the model's dining_table; tv is not a class of these models). Nothing is tuned on
# these photos: the block sizes are docs/ikea-rooms/run.sh's.
#
# Usage: bash docs/detect/run.sh [SHARED_DATA_DIR]   (default ../shared/data)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
shared=$(cd "${1:-$root/../shared/data}" && pwd)
ikea=$shared/ikea
real=$shared/real-boxes
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
bin=$root/target/release/bidirnet

mkdir -p "$work/data"
for c in chair couch dining_table; do ln -s "$ikea/$c" "$work/data/$c"; done
mkdir -p "$work/data/background"
python3 - "$ikea" "$work/data/background" <<'PY'
import json, os, sys
ikea, out = sys.argv[1], sys.argv[2]
rooms = json.load(open(os.path.join(ikea, "room_scenes.json")))
seats = ("chair", "sofa", "table", "stool", "bench", "desk")
for name, room in sorted(rooms.items()):
    if not any(s in item for item in room["items"] for s in seats):
        os.symlink(os.path.join(ikea, "room_scenes", name), os.path.join(out, name))
PY

for kind in dense conv; do
    "$bin" train --data "$work/data" --size 32 --features "$kind" --hidden 200,200 \
        --optimizer lbfgs --max-epochs 200 --finetune-epochs 400 --seed 1 --quiet \
        --out "$work/$kind"
    "$bin" localize-bench --model "$work/$kind" --annotations "$real/coco128/data.yaml" \
        --images "$real/coco128/images/val2017" --min-block 0.2 --max-block 0.8 --seed 1 \
        --json "$here/${kind}_coco128_val.json"
    "$bin" localize-bench --model "$work/$kind" \
        --annotations "$real/tiny_coco/annotations/instances_val2017.json" \
        --images "$real/tiny_coco/val2017" --min-block 0.2 --max-block 0.8 --seed 1 \
        --json "$here/${kind}_tiny_coco_val.json"
done
"$bin" localize --model "$work/dense" --image "$real/coco128/images/val2017/000000000139.jpg" \
    --all --threshold 0.99 --min-block 0.2 --max-block 0.8 --seed 1 \
    --out "$here/dense_000000000139.png"
