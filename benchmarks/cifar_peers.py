"""The CIFAR-10 peers of `bidirnet train --config experiments/cifar10.toml` (issue #23), on the
same image folders and the same machine:

- `--system cnn`: a PyTorch CNN trained from scratch for a wall-clock budget (`--budget`
  seconds, the bidirnet command's own time), with random horizontal flips: three blocks of two
  3×3 convolutions (32, 64, 128 channels, batch norm, ReLU) each followed by 2×2 max pooling,
  then dropout 0.3 and a linear layer to 10 classes (~290k weights); Adam, learning rate 1e-3
  then 3e-4 for the last quarter of the budget, batches of 128. The budget includes nothing but
  training (reading the folders and the final evaluation are timed apart).
- `--system logreg`: scikit-learn's multinomial logistic regression (L-BFGS, C = 1, at most 300
  iterations) on the standardized pixels.

Prints one JSON line: system, accuracy on --test, seconds (training and in all), images.

    python benchmarks/cifar_peers.py --system cnn --train DIR --test DIR --budget 600 --threads 2
"""

import argparse
import json
import os
import time

import numpy as np
from PIL import Image


def load_folder(root, per_class=None, seed=0):
    """Images (N, 32, 32, 3) uint8 and labels of an image folder (sorted class sub-folders,
    the same order as bidirnet's reader); `per_class` draws that many images of each class."""
    classes = sorted(c for c in os.listdir(root) if os.path.isdir(os.path.join(root, c)))
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for label, c in enumerate(classes):
        files = sorted(os.listdir(os.path.join(root, c)))
        if per_class is not None:
            files = [files[i] for i in sorted(rng.choice(len(files), per_class, replace=False))]
        for f in files:
            img = Image.open(os.path.join(root, c, f)).convert("RGB")
            if img.size != (32, 32):
                img = img.resize((32, 32), Image.BICUBIC)
            xs.append(np.asarray(img, dtype=np.uint8))
            ys.append(label)
    return np.stack(xs), np.array(ys), classes


def cnn(x_train, y_train, x_test, y_test, budget, seed):
    import torch
    import torch.nn as nn

    torch.manual_seed(seed)

    def block(cin, cout):
        return [
            nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(),
            nn.Conv2d(cout, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(),
            nn.MaxPool2d(2),
        ]

    net = nn.Sequential(*block(3, 32), *block(32, 64), *block(64, 128),
                        nn.Flatten(), nn.Dropout(0.3), nn.Linear(128 * 4 * 4, 10))
    mean = x_train.reshape(-1, 3).mean(0) / 255.0
    std = x_train.reshape(-1, 3).std(0) / 255.0

    def tensor(x):
        t = torch.from_numpy(x).float().div_(255.0)
        t = (t - torch.tensor(mean, dtype=torch.float32)) / torch.tensor(std, dtype=torch.float32)
        return t.permute(0, 3, 1, 2).contiguous()

    xt, yt = tensor(x_train), torch.from_numpy(y_train).long()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss_fn = nn.CrossEntropyLoss()
    gen = torch.Generator().manual_seed(seed)
    start = time.perf_counter()
    epochs, lowered = 0.0, False
    while time.perf_counter() - start < budget:
        perm = torch.randperm(len(xt), generator=gen)
        net.train()
        for i in range(0, len(xt), 128):
            elapsed = time.perf_counter() - start
            if elapsed >= budget:
                break
            if not lowered and elapsed >= 0.75 * budget:
                for g in opt.param_groups:
                    g["lr"] = 3e-4
                lowered = True
            idx = perm[i:i + 128]
            xb = xt[idx]
            flip = torch.rand(len(idx), generator=gen) < 0.5
            xb[flip] = xb[flip].flip(3)
            opt.zero_grad()
            loss = loss_fn(net(xb), yt[idx])
            loss.backward()
            opt.step()
            epochs += len(idx) / len(xt)
    train_seconds = time.perf_counter() - start
    net.eval()
    correct = 0
    with torch.no_grad():
        xs = tensor(x_test)
        for i in range(0, len(xs), 500):
            correct += (net(xs[i:i + 500]).argmax(1).numpy() == y_test[i:i + 500]).sum()
    return correct / len(y_test), train_seconds, {"epochs": round(epochs, 2)}


def logreg(x_train, y_train, x_test, y_test, seed):
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler

    start = time.perf_counter()
    scaler = StandardScaler().fit(x_train.reshape(len(x_train), -1) / 255.0)
    xtr = scaler.transform(x_train.reshape(len(x_train), -1) / 255.0)
    model = LogisticRegression(C=1.0, max_iter=300, random_state=seed).fit(xtr, y_train)
    train_seconds = time.perf_counter() - start
    acc = model.score(scaler.transform(x_test.reshape(len(x_test), -1) / 255.0), y_test)
    return acc, train_seconds, {"iterations": int(np.max(model.n_iter_))}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--system", choices=["cnn", "logreg"], required=True)
    p.add_argument("--train", required=True)
    p.add_argument("--test", required=True)
    p.add_argument("--per-class", type=int, default=None,
                   help="draw this many training images per class (the small-data run)")
    p.add_argument("--budget", type=float, default=600.0, help="CNN training seconds")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    t0 = time.perf_counter()
    x_train, y_train, classes = load_folder(a.train, a.per_class, a.seed)
    x_test, y_test, test_classes = load_folder(a.test)
    assert classes == test_classes, (classes, test_classes)
    read = time.perf_counter() - t0
    if a.system == "cnn":
        import torch
        torch.set_num_threads(a.threads)
        acc, train_s, extra = cnn(x_train, y_train, x_test, y_test, a.budget, a.seed)
    else:
        from threadpoolctl import threadpool_limits
        with threadpool_limits(a.threads):
            acc, train_s, extra = logreg(x_train, y_train, x_test, y_test, a.seed)
    print(json.dumps({"system": a.system, "accuracy": round(float(acc), 4),
                      "train_seconds": round(train_s, 1), "read_seconds": round(read, 1),
                      "seconds": round(time.perf_counter() - t0, 1),
                      "train_images": int(len(y_train)), "test_images": int(len(y_test)),
                      **extra}))


if __name__ == "__main__":
    main()
