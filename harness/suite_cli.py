"""The command-line options of suite evaluation and robustness sweeps (used by ``harness.cli``).

``--suite v1:test`` evaluates every scenario of a split (``v1:train:0-3``: some of them),
``--sweep FIELD=V1,V2`` repeats the evaluation at each level of one disturbance field or
reset-noise option (on the suite, or on ``--scenario``), ``--reset-noise
start=0.05,heading=0.3,phase=0.2`` and ``--disturbance FIELD=VALUE`` set reset options of every
episode (also for a plain single-scenario run).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from harness.criteria import DEFAULT_CRITERIA, SuccessCriteria
from harness.suite_eval import (
    DISTURBANCE_FIELDS,
    NOISE_OPTIONS,
    parse_disturbances,
    parse_reset_noise,
    parse_suite,
    parse_sweep,
)
from robotenv.scenario import Scenario

__all__ = ["SuitePlan", "add_arguments", "plan", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--suite``, ``--sweep``, ``--reset-noise`` and ``--disturbance`` to ``p``."""
    p.add_argument("--suite", default=None, metavar="VERSION:SPLIT[:ITEMS]",
                   help="evaluate every scenario of a suite split, e.g. v1:test (v1:train:0-3: "
                   "items 0 to 3); writes suite.md/.csv/.json: success per scenario and agent "
                   "and the success rate per agent with its 95%% Wilson interval (success as "
                   "harness/criteria.py defines it)")
    p.add_argument("--sweep", default=None, metavar="FIELD=V1,V2,...",
                   help="repeat the evaluation at each level of one field: a Disturbances field "
                   f"({', '.join(DISTURBANCE_FIELDS)}) or a reset-noise option "
                   f"({', '.join(NOISE_OPTIONS.values())}); writes robustness.md/.csv and "
                   "figures/robustness_FIELD.png (on --suite, or on --scenario alone)")
    p.add_argument("--reset-noise", default=None, metavar="start=M,heading=RAD,phase=RAD",
                   help="reset noise of every episode: std of the start offset [m], half-widths "
                   "of the start-heading and leader-phase offsets [rad] (any subset; the same "
                   "as --start-noise/--heading-noise/--phase-noise)")
    p.add_argument("--standstill-pace", type=float, default=None, metavar="F",
                   help="success criteria: a robot moving at least F times as far as its leader "
                   "is not standing still, however slow both are (default "
                   "robotenv.metrics.DEFAULT_STANDSTILL_PACE, 0.5; 1: the measure of the "
                   "reports before it, which counts a robot keeping up with a crawling leader)")
    p.add_argument("--disturbance", action="append", default=None, metavar="FIELD=VALUE",
                   help="a Disturbances field for every episode, as a reset option (repeat, or "
                   "comma-separate: obs_noise=0.01,actuation_noise=0.02)")


@dataclass(frozen=True)
class SuitePlan:
    """The checked suite options."""

    reset_options: dict[str, Any]
    """Reset options of every episode (noise and fixed disturbances)."""
    title: str | None
    """The suite as given (``v1:test``), or None for a single scenario."""
    scenarios: list[Scenario] | None
    """The suite's scenarios (None: a single-scenario run)."""
    sweep: tuple[str, list[float | int]] | None
    """The swept field and its levels."""
    criteria: SuccessCriteria
    """What a successful episode is (``--standstill-pace`` changes the default's)."""

    @property
    def is_suite(self) -> bool:
        """True if the run goes through :func:`harness.suite_eval.evaluate_suite`."""
        return self.scenarios is not None or self.sweep is not None


def plan(args: argparse.Namespace, parser: argparse.ArgumentParser) -> SuitePlan:
    """Check the suite options (a bad one ends the program through ``parser.error``)."""
    if args.max_episodes < 1:  # before the seeds are counted against it
        parser.error(f"--max-episodes must be >= 1, got {args.max_episodes}")
    ropts: dict[str, Any] = {
        k: getattr(args, k) for k in ("start_noise", "heading_noise", "phase_noise")
        if getattr(args, k) > 0
    }
    try:
        if args.reset_noise is not None:
            for k, v in parse_reset_noise(args.reset_noise).items():
                if k in ropts:
                    parser.error(f"--reset-noise sets {k} and so does --{k.replace('_', '-')}; "
                                 "give it once")
                ropts[k] = v
        ropts.update(parse_disturbances(args.disturbance or []))
        sweep = parse_sweep(args.sweep) if args.sweep is not None else None
        title, scenarios = parse_suite(args.suite) if args.suite is not None else (None, None)
    except ValueError as exc:
        parser.error(str(exc))
    if sweep is not None and sweep[0] in ropts:
        parser.error(f"--sweep varies {sweep[0]}, which is also set as a fixed reset option; "
                     "give it once")
    if args.suite is not None and args.scenario is not None:
        parser.error("give --suite or --scenario, not both")
    if scenarios is not None or sweep is not None:
        if args.gif or args.video:
            parser.error("--gif/--video animate one scenario: not with --suite or --sweep")
        import agents
        from harness.args import parse_seeds

        n_agents = (len(agents.available()) if "all" in args.agent
                    else len(dict.fromkeys(args.agent)))
        try:
            n_seeds = len(parse_seeds(args.seeds, limit=args.max_episodes))
        except ValueError as exc:
            parser.error(str(exc))
        n = n_agents * n_seeds * len(scenarios or [None]) * (len(sweep[1]) if sweep else 1)
        cap = args.max_episodes
        if n > cap:
            parser.error(f"{n} episodes (agents x seeds x scenarios x levels), more than "
                         f"--max-episodes {cap}; raise it if you mean it")
    criteria = DEFAULT_CRITERIA
    if args.standstill_pace is not None and scenarios is None and sweep is None:
        parser.error("--standstill-pace sets the success criteria of a --suite or --sweep run; "
                     "give one of those")
    if args.standstill_pace is not None:
        try:
            criteria = dataclasses.replace(criteria, standstill_pace=args.standstill_pace)
        except ValueError as exc:
            parser.error(f"--standstill-pace: {exc}")
    return SuitePlan(ropts, title, scenarios, sweep, criteria)


def run(args: argparse.Namespace, base, suite: SuitePlan, say: Callable[..., None]) -> int:
    """Run the suite or sweep of ``suite`` with the agents, seeds and folder of ``base``."""
    from harness.storage import OutputError
    from harness.suite_eval import evaluate_suite
    from harness.suite_report import agent_table

    scenarios = suite.scenarios if suite.scenarios is not None else [base.scenario]
    title = suite.title or scenarios[0].name
    field = suite.sweep[0] if suite.sweep else None
    try:
        res = evaluate_suite(
            base.agents, scenarios, base.seeds, out=base.folder, title=title, steps=args.steps,
            options=base.options, reset_options=suite.reset_options, sweep=suite.sweep,
            settling_time=args.settling_time, workers=args.workers, backend=args.backend,
            ray_address=args.ray_address, figures=not args.no_figures,
            progress=not args.quiet and sys.stderr.isatty(), resume=args.resume,
            fail_fast=args.fail_fast, criteria=suite.criteria, say=say,
        )
    except (OutputError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: writing to {str(base.folder.path)!r} failed: {exc}; the episodes that "
              "finished are kept (run again with --resume)", file=sys.stderr)
        return 1
    finally:
        base.folder.close()
    if res.interrupted is not None:
        print(f"interrupted by {res.interrupted}: {len(res.episodes)} of {res.planned} "
              f"episodes in the report in {str(res.out)!r}; run again with --resume to finish",
              file=sys.stderr)
        return res.exit_code
    if args.json:
        from harness.report import finite_or_none

        print(json.dumps(finite_or_none({"agents": res.agents, "scenarios": res.scenarios}),
                         indent=2))
    elif not args.quiet:
        print(agent_table(res.agents, field=field))
    if res.failed:
        print(f"error: {res.failed} of {res.planned} episode(s) failed (listed in "
              f"{str(res.out / 'suite.md')!r})", file=sys.stderr)
    else:
        say(f"wrote {res.out} (suite.md" + (", robustness.md" if field else "") + ")")
    return res.exit_code

