"""Benchmarks that print figures (never timed assertions): ``python scripts/benchmark.py TARGET``.

Targets: ``env`` (env step rate vs MPE2 simple_spread), ``vector`` (batched env vs VMAS
against num_envs, PPO throughput of the vector route), ``optim`` (PSO vs pyswarms, MOPSO vs
NSGA-II), ``mpc`` (controller time per step beside the paper's Table 1, with closed-loop
quality), ``all``.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

TARGETS = {
    "env": "_bench_env",
    "vector": "_bench_vector",
    "optim": "_bench_optim",
    "mpc": "_bench_mpc",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    target, rest = argv[0], argv[1:]
    names = list(TARGETS) if target == "all" else [target]
    for name in names:
        if name not in TARGETS:
            print(
                f"unknown benchmark {name!r}; choose from {', '.join(TARGETS)} or all",
                file=sys.stderr,
            )
            return 2
    rc = 0
    for name in names:
        print(f"\n=== benchmark: {name} ===", flush=True)
        rc |= importlib.import_module(TARGETS[name]).main(rest)
    return rc


if __name__ == "__main__":
    sys.exit(main())
