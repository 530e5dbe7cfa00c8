"""Evaluate controllers in robotenv: ``python scripts/evaluate.py --agent mopso``.

A thin wrapper over :func:`harness.cli.main`; run with ``--help`` for the options.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a clone, no install

from harness.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(prog="scripts/evaluate.py"))
