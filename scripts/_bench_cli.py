"""What the benchmark command lines share: one-line user errors (exit 2) and argument checks."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

__all__ = ["ArgumentParser", "UserError", "positive_int", "run"]


class UserError(Exception):
    """A mistake of the caller (argument, missing optional package): one line, exit 2."""


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` that reports a bad argument as one line on stderr (exit 2), no usage dump."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def run(prog: str, main: Callable[[list[str] | None], int], argv: list[str] | None) -> int:
    """``main(argv)``, with a :class:`UserError` as ``prog: error: ...`` on stderr, exit 2.

    Anything else keeps its traceback: past the argument checks, an exception is a bug.
    """
    try:
        return main(argv)
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
