"""Rewrite the README's section on the paper's claims from a run: ``make readme-claims``.

``python scripts/readme_claims.py [RESULTS] [--readme README.md] [--check]`` reads
``RESULTS/paper.json`` (``RESULTS`` a folder written by ``scripts/reproduce_paper.py``, or the
``paper.json`` itself; default ``results/paper``) and replaces the text between the two marker
comments of the README (:data:`harness.readme.README_BEGIN`, :data:`harness.readme.README_END`)
with the table of that run, naming the command that produced it. ``--check`` changes nothing and
exits 1 if the README differs from what it would write. A thin wrapper over
:func:`harness.readme.main`.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a clone, no install

from harness.readme import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(prog="scripts/readme_claims.py"))
