"""Reproduce the paper's table, figures and claims: ``python scripts/reproduce_paper.py``.

A thin wrapper over :func:`robotenv.paper.main` (``make evaluate`` runs it with
``--out results/paper``); run with ``--help`` for the options.
"""

import sys

from robotenv.paper import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/reproduce_paper.py"))
