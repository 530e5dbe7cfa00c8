"""Reproduce the paper's table, figures and claims: ``python scripts/reproduce_paper.py``.

A thin wrapper over :func:`harness.paper.main` (``make evaluate`` runs it with
``--out results/paper``); run with ``--help`` for the options.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a clone, no install

from harness.paper import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(prog="scripts/reproduce_paper.py"))
