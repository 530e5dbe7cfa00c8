"""Command-line pieces shared by ``harness.cli`` and ``harness.paper``.

One-line user errors (:class:`ArgumentParser`), the seed syntax and its cap, the checks of
``--seeds``/``--steps``/``--workers``, and importing an agent's class by name.
"""

from __future__ import annotations

import argparse
from typing import NoReturn

__all__ = [
    "MAX_EPISODES",
    "ArgumentParser",
    "DefaultsHelpFormatter",
    "agent_class",
    "check_run_args",
    "parse_seeds",
]

MAX_EPISODES = 1000
"""Largest number of episodes (agents x seeds) one run starts unless ``--max-episodes`` says
more: a typo such as ``--seeds 0-100000`` fails at once instead of running for days."""


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Show defaults, except ``None`` and ``False`` (the help text says what those mean)."""

    def _get_help_string(self, action):
        if action.default in (None, False):
            return action.help
        return super()._get_help_string(action)


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` with user errors as one line on stderr (``prog: error: ...``), exit 2."""

    def error(self, message: str) -> NoReturn:  # noqa: D102
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


def parse_seeds(text: str, limit: int | None = None) -> list[int]:
    """Parse ``"0-19"``, ``"0,3,5"`` or a mix (``"0-3,7"``) into sorted unique seeds >= 0.

    With ``limit``, more than ``limit`` seeds is an error (found before any list is built).
    """
    hint = "use a list or inclusive range of integers >= 0, e.g. '0-19', '0,3,5' or '0-3,7'"
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(not p for p in parts):
        raise ValueError(f"bad --seeds {text!r}: {hint}")
    ranges = []
    for p in parts:
        lo, sep, hi = p.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"bad --seeds {text!r}: {p!r} is not an integer or a range; "
                             f"{hint}") from None
        if a < 0 or b < 0:
            raise ValueError(f"bad --seeds {text!r}: seeds must be >= 0; {hint}")
        if b < a:
            raise ValueError(f"bad --seeds {text!r}: range {p!r} runs backwards; {hint}")
        ranges.append((a, b))
    if limit is not None:
        count, end = 0, -1
        for a, b in sorted(ranges):  # size of the union, without building it
            if b > end:
                count += b - max(a, end + 1) + 1
                end = b
        if count > limit:
            raise ValueError(f"--seeds {text!r} asks for {count} seeds, more than {limit}; "
                             "raise --max-episodes if you mean it")
    seeds: set[int] = set()
    for a, b in ranges:
        seeds.update(range(a, b + 1))
    return sorted(seeds)


def check_run_args(parser: argparse.ArgumentParser, args: argparse.Namespace,
                   n_agents: int = 1) -> list[int]:
    """Check ``--seeds``, ``--steps``, ``--workers`` and the episode cap (shared with paper).

    Returns the seeds; a bad value ends the program through ``parser.error``.
    """
    cap = getattr(args, "max_episodes", None)
    if cap is None:  # not ``or``: --max-episodes 0 is refused, not the default
        cap = MAX_EPISODES
    if cap < 1:
        parser.error(f"--max-episodes must be >= 1, got {cap}")
    try:
        seeds = parse_seeds(args.seeds, limit=cap // max(n_agents, 1) or 1)
    except ValueError as exc:
        parser.error(str(exc))
    if len(seeds) * n_agents > cap:
        parser.error(f"{n_agents} agent(s) x {len(seeds)} seeds = {len(seeds) * n_agents} "
                     f"episodes, more than --max-episodes {cap}; raise it if you mean it")
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    return seeds


def agent_class(name: str):
    """Import the class registered as ``name`` (raises on failure) and its target."""
    import agents

    return agents.load_class(name), agents.target(name)
