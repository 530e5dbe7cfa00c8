"""``python -m harness``: the evaluation command line (:func:`harness.cli.main`)."""

import sys

from harness.cli import main

sys.exit(main(prog="python -m harness"))
