"""Evaluate controllers in robotenv: ``python scripts/evaluate.py --agent mopso``.

A thin wrapper over :func:`robotenv.evaluate.main`; run with ``--help`` for the options.
"""

import sys

from robotenv.evaluate import main

if __name__ == "__main__":
    sys.exit(main(prog="scripts/evaluate.py"))
