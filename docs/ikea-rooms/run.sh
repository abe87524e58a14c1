#!/usr/bin/env bash
# The randomized block localizer on real room photos (issue #3's example; not a test).
#
# A detector for chair / couch / dining_table is trained on the IKEA product photos of
# ../shared/data/ikea (plain backgrounds), with a fourth class, "background": the room photos
# whose item lists name no seat and no table. It then searches a few rooms that do hold a
# chair or a sofa, and the annotated scenes land next to this script. The room photos have no
# boxes, so there is nothing to score: this shows what the thesis' method does on real photos.
#
# Usage: bash docs/ikea-rooms/run.sh [IKEA_DIR]   (default ../shared/data/ikea)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
ikea=$(cd "${1:-$root/../shared/data/ikea}" && pwd)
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

"$bin" train --data "$work/data" --size 32 --hidden 200,200 --optimizer lbfgs \
    --max-epochs 200 --finetune-epochs 400 --seed 1 --quiet --out "$work/model"

: > "$here/results.md"
echo "| room | place | target | found | probability | box (x, y, side) | blocks | time (ms) |" >> "$here/results.md"
echo "|---|---|---|---|---|---|---|---|" >> "$here/results.md"
while read -r file target; do
    name=${file%%__*}
    "$bin" localize --model "$work/model" --image "$ikea/room_scenes/$file" --target "$target" \
        --min-block 0.2 --max-block 0.8 --seed 1 --quiet \
        --out "$work/$name-$target.png" --json "$work/$name-$target.json"
    # The repository keeps three of the annotated scenes (about 1 MB each); KEEP=all keeps
    # every one.
    if [[ ${KEEP:-} == all ]] || grep -qx "$name-$target" "$here/kept.txt"; then
        cp "$work/$name-$target.png" "$here/$name-$target.png"
    fi
    python3 - "$work/$name-$target.json" "$ikea/room_scenes.json" "$file" "$target" \
        >> "$here/results.md" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
place = json.load(open(sys.argv[2]))[sys.argv[3]]["place"]
name = sys.argv[3].split("__")[0]
b = d["block"] or {"x": "-", "y": "-", "w": "-"}
print(f"| {name} | {place} | {sys.argv[4]} | {'yes' if d['found'] else 'no'} | {d['probability']:.3f} | "
      f"{b['x']}, {b['y']}, {b['w']} | {d['blocks_tried']} | {d['elapsed_ms']:.1f} |")
PY
done < "$here/rooms.txt"
cat "$here/results.md"
