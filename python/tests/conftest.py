"""Shared fixtures: small data (scikit-learn's 8 × 8 digits), the CLI binary."""

import os
import pathlib
import struct

import numpy as np
import pytest
from sklearn.datasets import load_digits

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def digits():
    """The 1797 8 × 8 digits, pixels scaled to [0, 1] (float32), labels 0..9."""
    d = load_digits()
    return (d.data / 16.0).astype(np.float32), d.target


@pytest.fixture(scope="session")
def cli():
    """The `bidirnet` binary built by `cargo build --release` (BIDIRNET_BIN overrides)."""
    path = pathlib.Path(os.environ.get("BIDIRNET_BIN", ROOT / "target" / "release" / "bidirnet"))
    if not path.exists():
        pytest.skip(f"no CLI binary at {path} (cargo build --release)")
    return str(path)


def write_idx(path, images_u8, labels=None):
    """IDX files (MNIST's format): images (n, rows, cols) u8, labels (n,) u8."""
    n, rows, cols = images_u8.shape
    with open(path, "wb") as f:
        f.write(struct.pack(">iiii", 0x00000803, n, rows, cols))
        f.write(np.ascontiguousarray(images_u8, dtype=np.uint8).tobytes())
    if labels is not None:
        with open(str(path) + ".labels", "wb") as f:
            f.write(struct.pack(">ii", 0x00000801, n))
            f.write(np.asarray(labels, dtype=np.uint8).tobytes())
        return str(path) + ".labels"
    return None
