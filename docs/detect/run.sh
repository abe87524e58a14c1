#!/usr/bin/env bash
# The localizer on real photos with boxes (issue #14; not a test):
# 1. `bidirnet detector` (experiments/real_detector.toml): a chair / couch / dining_table / tv
#    + background detector trained on the IKEA product photos, crops of the train2017 halves
#    of ../shared/data/real-boxes and blocks away from their boxes, the IKEA rooms without
#    seats or tables, one round of hard examples; its search threshold chosen on the val2017
#    halves, where it is also scored. Once on convolutional features (the config's), once on
#    the blocks' pixels (--features dense). Reports: {conv,dense}_{coco128,tiny_coco}_val.json.
# 2. the same detector's --all on one val2017 living room, drawn.
#
# Usage: bash docs/detect/run.sh [SHARED_DATA_DIR]   (default ../shared/data)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
shared=$(cd "${1:-$root/../shared/data}" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
bin=$root/target/release/bidirnet

for kind in conv dense; do
    "$bin" detector --data "$shared" --features "$kind" --seed 1 --quiet --out "$work/$kind"
    cp "$work/$kind/val_0.json" "$here/${kind}_coco128_val.json"
    cp "$work/$kind/val_1.json" "$here/${kind}_tiny_coco_val.json"
    cp "$work/$kind/report.json" "$here/${kind}_report.json"
done
threshold=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['chosen_threshold'])" "$work/conv/report.json")
"$bin" localize --model "$work/conv/model" \
    --image "$shared/real-boxes/coco128/images/val2017/000000000139.jpg" \
    --all --threshold "$threshold" --min-block 0.2 --max-block 0.8 \
    --aspect-ratios "$(python3 -c "import json,sys; print(','.join(str(round(r, 3)) for r in json.load(open(sys.argv[1]))['aspect_ratios']))" "$work/conv/report.json")" \
    --seed 1 --out "$here/conv_000000000139.png"
