"""Benchmarks that print figures (never timed assertions): ``python scripts/benchmark.py TARGET``.

Targets: ``env`` (env step rate vs MPE2 simple_spread), ``vector`` (batched env vs VMAS
against num_envs, PPO throughput of the vector route), ``optim`` (PSO vs pyswarms, MOPSO vs
NSGA-II), ``mpc`` (controller time per step beside the paper's Table 1, with closed-loop
quality), ``all`` (each in turn, with the same options).

``benchmark.py TARGET --help`` lists a target's options; every target takes ``--smoke`` (a
second or two of work, to check that it runs with the installed versions: the test suite runs
it). A user error (bad option, missing optional package) is one line on stderr, exit code 2.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _bench_cli import UserError, run  # noqa: E402

TARGETS = {
    "env": "_bench_env",
    "vector": "_bench_vector",
    "optim": "_bench_optim",
    "mpc": "_bench_mpc",
}
"""Target name -> module (in scripts/) whose ``main(argv) -> int`` runs it."""


def main(argv: list[str] | None = None) -> int:
    """Run the target(s) named by the first argument with the remaining arguments."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    choices = f"{', '.join(TARGETS)} or all"
    if not argv or argv[0].startswith("-"):
        raise UserError(f"give a target first ({choices}), e.g. benchmark.py env --smoke")
    target, rest = argv[0], argv[1:]
    if target != "all" and target not in TARGETS:
        raise UserError(f"unknown benchmark {target!r}; choose from {choices}")
    names = list(TARGETS) if target == "all" else [target]
    rc = 0
    for name in names:
        if len(names) > 1:
            print(f"\n=== benchmark: {name} ===", flush=True)
        rc |= importlib.import_module(TARGETS[name]).main(rest)
    return rc


if __name__ == "__main__":
    prog = "benchmark.py" + (f" {sys.argv[1]}" if sys.argv[1:2] and sys.argv[1] in TARGETS else "")
    sys.exit(run(prog, main, None))
