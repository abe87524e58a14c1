#!/usr/bin/env bash
# The detector against its classical peer, in one run, on the validation splits of the two
# small VOC sets (BCCD and the raccoons; their test photos are held out): `bidirnet detector`
# with experiments/bccd.toml and experiments/raccoon.toml, and Dalal & Triggs' HOG + linear SVM
# (../shared/peers/detection/hog_svm.py, settings chosen on the same validation photos,
# --val-only: the test photos are not touched). Prints AP@0.5 per class and mAP of each, the
# CPU named; the logs and reports go to $OUT (default target/detection-bench).
# Needs: a release build, and python3 with numpy scipy scikit-learn scikit-image pillow
# (PYTHON=... to choose the interpreter).
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${DATA:-../shared/data}"
OUT="${OUT:-target/detection-bench}"
PYTHON="${PYTHON:-python3}"
PEER=../shared/peers/detection/hog_svm.py
mkdir -p "$OUT"
grep -m1 "model name" /proc/cpuinfo | sed 's/.*: /CPU: /'
nproc | sed 's/^/cores: /'
for set in bccd raccoon; do
  if [ ! -d "$DATA/$set/Annotations" ]; then echo "skipped $set: $DATA/$set is absent"; continue; fi
  /usr/bin/time -f "bidirnet $set: %e s wall, %M kB peak" ./target/release/bidirnet detector \
    --config "experiments/$set.toml" --data "$DATA/$set" --quiet --out "$OUT/bidirnet-$set" \
    > "$OUT/bidirnet-$set.log"
  tail -n +2 "$OUT/bidirnet-$set.log"
done
if [ -f "$PEER" ]; then
  "$PYTHON" "$PEER" --train "$DATA/bccd" --test "$DATA/bccd" --val-only \
    --val-list "$DATA/bccd/ImageSets/Main/val.txt" \
    --cells-for RBC=6,8 WBC=8,12 Platelets=4,5 --Cs 0.1 1 --rounds 1 2 --nms 0.3 0.5 \
    --name BCCD > "$OUT/hog_svm-bccd.log" 2>&1
  grep "chosen" "$OUT/hog_svm-bccd.log" | sed 's/^/HOG+SVM BCCD val: /'
  "$PYTHON" "$PEER" --train "$DATA/raccoon" --test "$DATA/raccoon" --val-only --val-count 32 \
    --cells 4 6 8 --pos-crop warp same-shape --Cs 0.01 0.1 1 --rounds 1 2 --nms 0.3 0.5 \
    --name raccoon > "$OUT/hog_svm-raccoon.log" 2>&1
  grep "chosen" "$OUT/hog_svm-raccoon.log" | sed 's/^/HOG+SVM raccoon val: /'
else
  echo "skipped the HOG + SVM peer: $PEER is absent"
fi
