#!/usr/bin/env python3
"""Execute every notebook of this folder headless, in memory, with nbclient.

Usage (from anywhere):

    BIDIRNET_RESULTS=/path/results [BIDIRNET_BIN=/path/bidirnet] python notebooks/run_all.py [--out DIR]

The notebooks are never written back: the committed files stay without outputs. With
``--out DIR`` the executed copies are written to DIR. The kernel is this interpreter
(``sys.executable``, so the virtual environment running this script, which needs
``ipykernel``), through a temporary kernel spec named ``python3``; nothing is installed into
the user's Jupyter folders. Exits 1 if any cell of any notebook fails, 2 on bad usage.
"""
import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError, CellTimeoutError

HERE = Path(__file__).resolve().parent
ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def kernel_manager(spec_dir: Path) -> KernelManager:
    """A kernel manager whose `python3` kernel is this very interpreter."""
    kdir = spec_dir / "python3"
    kdir.mkdir(parents=True, exist_ok=True)
    (kdir / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Python 3 (run_all)",
        "language": "python",
    }))
    ksm = KernelSpecManager(kernel_dirs=[str(spec_dir)], ensure_native_kernel=False)
    return KernelManager(kernel_name="python3", kernel_spec_manager=ksm)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="write the executed notebooks into this folder")
    ap.add_argument("--timeout", type=int, default=600, help="seconds per cell (default 600)")
    ap.add_argument("notebooks", nargs="*", type=Path,
                    help="notebooks to run (default: every *.ipynb of this folder)")
    args = ap.parse_args()

    # Relative paths in the environment are meant relative to where this script is called
    # from; the kernels run in the notebooks folder, so hand them absolute paths.
    for var in ("BIDIRNET_RESULTS", "BIDIRNET_BIN"):
        if os.environ.get(var):
            os.environ[var] = str(Path(os.environ[var]).resolve())
    os.environ["MPLBACKEND"] = "Agg"

    paths = [p.resolve() for p in args.notebooks] or sorted(HERE.glob("*.ipynb"))
    if not paths:
        print(f"no notebook found in {HERE}", file=sys.stderr)
        return 2
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)

    print(f"kernel: {sys.executable}; results: {os.environ.get('BIDIRNET_RESULTS', '(default ../results)')}")
    failed = 0
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bidirnet-kernels-") as spec_dir:
        for path in paths:
            nb = nbformat.read(path, as_version=4)
            client = NotebookClient(
                nb,
                km=kernel_manager(Path(spec_dir)),
                timeout=args.timeout,
                kernel_name="python3",
                resources={"metadata": {"path": str(HERE)}},
            )
            t0 = time.perf_counter()
            error = None
            try:
                client.execute()
            except CellExecutionError as e:
                # The full message repeats the cell's source; keep the traceback's tail and
                # the error itself.
                tb = ANSI.sub("", str(e)).rstrip().splitlines()
                error = "\n".join(tb[-12:])
                if e.ename and e.ename not in tb[-1]:
                    error += f"\n{e.ename}: {e.evalue}"
            except CellTimeoutError as e:
                error = f"cell timed out after {args.timeout} s: {ANSI.sub('', str(e))[:2000]}"
            except Exception as e:  # kernel died, bad notebook, ...
                error = f"{type(e).__name__}: {e}"
            dt = time.perf_counter() - t0
            if args.out:
                nbformat.write(nb, args.out / path.name)
            if error is None:
                print(f"ok    {path.name}  {dt:6.1f} s")
            else:
                failed += 1
                print(f"FAIL  {path.name}  {dt:6.1f} s")
                print("      " + error.strip().replace("\n", "\n      "))
    print(f"all notebooks ran in {time.perf_counter() - t_all:.1f} s")
    print(f"notebooks: {len(paths) - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
