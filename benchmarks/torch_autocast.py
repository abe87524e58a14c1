"""Runs one of the PyTorch peers (../shared/peers, e.g. sae_torch.py) under
`torch.autocast("cpu", dtype=torch.bfloat16)`: PyTorch's bf16 mode on the CPU (issue #17).
Autocast runs the matrix products (addmm, mm, matmul) in bf16 on oneDNN (AMX where the
CPU has it) and what follows them in the dtype they return, as a PyTorch user would get
by wrapping the same code; the peer's own lines still say "float32" (its tensors' dtype),
so this prints a first line saying autocast is on.

usage: python benchmarks/torch_autocast.py PEER_SCRIPT [the peer's arguments]
       (run from the peers' folder: the peer imports its `common`)
"""
import os
import runpy
import sys

if len(sys.argv) < 2:
    sys.exit("usage: torch_autocast.py PEER_SCRIPT [ARGS...]")
script = os.path.abspath(sys.argv[1])
sys.argv = [script] + sys.argv[2:]
# The peer's common.pin_threads sets the OpenMP thread count from --threads; torch reads it
# when it is imported, which happens here first, so set it before.
if "--threads" in sys.argv:
    os.environ["OMP_NUM_THREADS"] = sys.argv[sys.argv.index("--threads") + 1]
sys.path.insert(0, os.path.dirname(script))

import torch  # noqa: E402

print(f"# autocast cpu bfloat16 (torch {torch.__version__}, oneDNN "
      f"{'on' if torch.backends.mkldnn.is_available() else 'off'}): {os.path.basename(script)}")
with torch.autocast("cpu", dtype=torch.bfloat16):
    runpy.run_path(script, run_name="__main__")
