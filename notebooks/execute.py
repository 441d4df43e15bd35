"""Run the notebooks top to bottom and store each with its outputs (printed figures, plots, the
meshcat scene), so that it reads on a code host without running: ``make notebooks``.

    python notebooks/execute.py [NOTEBOOK.ipynb ...]     # default: every notebook beside this file

Each runs in a fresh temporary directory (what it writes is discarded); cell timings are not
stored, so a rerun that computes the same figures changes only what differs.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import nbclient
import nbformat


def execute_in_place(path: Path, timeout_s: int = 600) -> None:
    """Execute ``path`` and write it back with its outputs; a failing cell raises, leaving it as it was."""
    notebook = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory() as work:
        nbclient.NotebookClient(notebook, timeout=timeout_s, kernel_name="python3", record_timing=False,
                                resources={"metadata": {"path": work}}).execute()
    nbformat.write(notebook, path)


def main(argv: list[str]) -> int:
    paths = [Path(a) for a in argv] or sorted(Path(__file__).resolve().parent.glob("*.ipynb"))
    for path in paths:
        print(f"executing {path.name}", flush=True)
        execute_in_place(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
