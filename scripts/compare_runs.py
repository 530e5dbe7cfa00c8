"""Did a change help? ``python scripts/compare_runs.py BASE CAND [BASE CAND ...]``.

Pairs the episodes of evaluation output folders run before and after a change, judges both
alike, and prints mended / broken episodes with a sign test and the paired RMSE change with
an interval. A thin wrapper over :func:`harness.compare.main`; ``--help`` for the options.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a clone, no install

from harness.compare import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(prog="scripts/compare_runs.py"))
