#!/usr/bin/env python3
"""Python-vs-CLI overhead of training: the same work (scikit-learn's 1797 digits written as
IDX, the same settings and seed) through `bidirnet train` and through
`StackedAutoencoderClassifier.fit` + `save`, best of N runs each, alternating.

    python python/benchmarks/overhead.py [--bin target/release/bidirnet] [--runs 3]

The CLI's time is the whole process (start, read, train, save the model, report.json and two
confusion PNGs); Python's is load_dataset + fit + save. Prints both and the overhead in %,
for the wall times and for the training stages alone (their `seconds` in report.json and
`stages_`), best and median of the runs. On a busy machine the runs scatter by tens of %:
read the best.
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from sklearn.datasets import load_digits

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from conftest import write_idx  # noqa: E402

import bidirnet  # noqa: E402

HIDDEN, EPOCHS, FINETUNE, SEED = (100, 50), 150, 150, 1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=str(pathlib.Path(__file__).resolve().parents[2] / "target/release/bidirnet"))
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    d = load_digits()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bidirnet-bench-"))
    images = np.rint(d.data.reshape(-1, 8, 8) * 15).astype(np.uint8)
    labels = write_idx(tmp / "digits.idx", images, d.target)
    data = str(tmp / "digits.idx")
    cli_times, py_times, cli_train, py_train = [], [], [], []
    for r in range(a.runs):
        t = time.perf_counter()
        subprocess.run([a.bin, "train", "--data", data, "--labels", labels,
                        "--hidden", ",".join(map(str, HIDDEN)), "--max-epochs", str(EPOCHS),
                        "--finetune-epochs", str(FINETUNE), "--seed", str(SEED), "--quiet",
                        "--out", str(tmp / f"cli{r}")], check=True, capture_output=True)
        cli_times.append(time.perf_counter() - t)
        report = json.loads((tmp / f"cli{r}" / "report.json").read_text())
        cli_train.append(sum(st["seconds"] for st in report["stages"]))
        t = time.perf_counter()
        X, y, names, shape = bidirnet.load_dataset(data, labels)
        clf = bidirnet.StackedAutoencoderClassifier(
            hidden_sizes=HIDDEN, max_epochs=EPOCHS, finetune_epochs=FINETUNE,
            image_shape=shape, random_state=SEED).fit(X, y)
        clf.save(tmp / f"py{r}")
        py_times.append(time.perf_counter() - t)
        py_train.append(sum(st["seconds"] for st in clf.stages_))
        same = (tmp / f"cli{r}/model.safetensors").read_bytes() == (tmp / f"py{r}/model.safetensors").read_bytes()
        print(f"run {r + 1}: CLI {cli_times[-1]:.3f} s, Python {py_times[-1]:.3f} s, same model bytes: {same}")
    for what, cs, ps in [("wall", cli_times, py_times), ("training stages", cli_train, py_train)]:
        for stat, f in [("best", min), ("median", statistics.median)]:
            c, p = f(cs), f(ps)
            print(f"{what}, {stat} of {a.runs}: CLI {c:.3f} s, Python {p:.3f} s, "
                  f"overhead {100 * (p - c) / c:+.1f}%")


if __name__ == "__main__":
    main()
