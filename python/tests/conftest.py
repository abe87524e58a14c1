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


def write_png_gray(path, pixels_u8):
    """A gray 8-bit PNG (no dependency): pixels (h, w) u8."""
    import zlib

    h, w = pixels_u8.shape
    raw = b"".join(b"\x00" + np.ascontiguousarray(row, dtype=np.uint8).tobytes() for row in pixels_u8)

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def image_folder(root, per_class, side=16, seed=0):
    """An image folder (one sub-folder per class) of gray PNGs: class "bars" holds vertical
    stripes, class "rings" concentric rings, each with its own phase and noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:side, 0:side].astype(np.float64)
    for name in ("bars", "rings"):
        d = pathlib.Path(root) / name
        d.mkdir(parents=True, exist_ok=True)
        for i in range(per_class):
            phase = rng.uniform(0, 2 * np.pi)
            if name == "bars":
                v = np.sin(xx * rng.uniform(0.6, 1.2) + phase)
            else:
                v = np.sin(np.hypot(yy - side / 2, xx - side / 2) * rng.uniform(0.6, 1.2) + phase)
            v = 0.5 + 0.4 * v + rng.normal(0, 0.05, v.shape)
            write_png_gray(d / f"{i:03d}.png", np.clip(v * 255, 0, 255).astype(np.uint8))
    return str(root)
