"""The command line of the evaluation harness.

``scripts/evaluate.py``, ``robotenv-evaluate``, ``python -m harness``::

    python scripts/evaluate.py --agent mopso                      # paper scenario, seed 0
    python scripts/evaluate.py --agent pso mopso ws --seeds 0-19 --scenario paper --out results/x
    python scripts/evaluate.py --agent all --scenario my.toml --workers 2 --gif
    python scripts/evaluate.py --agent ppo --model models/ppo_paper.zip   # on its own scenario
    python scripts/evaluate.py --agent pso --seeds 0-99 --out results/x --resume

Every argument, the output folder and every ``--model`` (loaded once) are checked before the
first episode; a user error is one line on stderr and exit code 2. Exit codes: 0 all episodes
finished, 1 some failed (recorded in the summary), 2 bad usage, 130/143 stopped by
SIGINT/SIGTERM (the summary of what finished is written; ``--resume`` runs the rest).
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import sys
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, NoReturn

from harness.args import (
    MAX_EPISODES,
    ArgumentParser,
    DefaultsHelpFormatter,
    agent_class,
    check_run_args,
    parse_seeds,
)
from harness.evaluation import evaluate
from harness.storage import OutputError, OutputFolder
from harness.sweep import BACKENDS, Interrupted, import_ray, interrupts
from robotenv.scenario import MAX_MAGNITUDE, Scenario, get_scenario, preset_names

__all__ = [
    "MAX_EPISODES",
    "RL_AGENTS",
    "ArgumentParser",
    "build_parser",
    "check_run_args",
    "main",
    "parse_seeds",
]

RL_AGENTS = ("ppo", "sac", "td3")
"""Agents that need a saved model (``--model``); left out of ``--agent all`` without one."""


def _fail(message: str) -> NoReturn:
    """A user error found after parsing: one line, exit code 2."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(2)


def _required_options(cls) -> list[str]:
    """Keyword arguments of a controller class without a default (besides the scenario)."""
    params = list(inspect.signature(cls).parameters.values())[1:]
    return [
        p.name for p in params
        if p.default is inspect.Parameter.empty
        and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]


def _parse_models(values: Sequence[str] | None) -> tuple[str | None, dict[str, str]]:
    bare: str | None = None
    named: dict[str, str] = {}
    for v in values or []:
        name, sep, path = v.partition("=")
        if sep and name in RL_AGENTS:
            named[name] = path
        else:
            if bare is not None:
                raise ValueError("give one bare --model PATH, or NAME=PATH per RL agent")
            bare = v
    return bare, named


def parse_agent_options(values: Sequence[str] | None) -> dict[str, dict[str, Any]]:
    """``["pso.horizon=15", "pso.weights.arc_follow=0.5"]`` -> per agent ``{option: value}``.

    The values are Python literals (``15``, ``0.5``, ``"lanes"``, ``(0, 1)``); anything else is
    kept as a string. ``weights.FIELD`` options are collected in a ``"weights"`` dict (turned
    into the agent's own weights with those fields replaced by :func:`_agent_weights`).
    """
    import ast

    out: dict[str, dict[str, Any]] = {}
    for v in values or []:
        target, sep, text = v.partition("=")
        agent, dot, field = target.strip().partition(".")
        if not (sep and dot and agent and field and text.strip()):
            raise ValueError(f"--option must look like AGENT.OPTION=VALUE or "
                             f"AGENT.weights.FIELD=VALUE (e.g. pso.horizon=15), got {v!r}")
        try:
            value = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            value = text.strip()
        opts = out.setdefault(agent, {})
        if field.startswith("weights."):
            sub = field[len("weights."):]
            if not sub or "." in sub:
                raise ValueError(f"--option {v!r}: expected AGENT.weights.FIELD=VALUE")
            opts.setdefault("weights", {})[sub] = value
        elif "." in field:
            raise ValueError(f"--option {v!r}: nested options other than weights.FIELD are "
                             "not supported")
        else:
            if field == "weights":
                raise ValueError(f"--option {v!r}: give weight fields one by one, "
                                 "AGENT.weights.FIELD=VALUE")
            opts[field] = value
    return out


def _agent_weights(name: str, sc: Scenario, opts: dict[str, Any]) -> dict[str, Any]:
    """``opts`` with a ``weights`` dict replaced by the agent's own weights with those fields.

    The base is what the agent (and its variant) uses without the option, so ``pso:paper``
    keeps the paper's weights and a controller's own defaults (``side_room``...) stay.
    """
    if not isinstance(opts.get("weights"), dict):
        return opts
    import dataclasses

    import agents

    fields = opts["weights"]
    rest = {k: v for k, v in opts.items() if k != "weights"}
    base = getattr(agents.make(name, sc, **rest), "weights", None)
    if base is None or not dataclasses.is_dataclass(base):
        raise ValueError(f"agent {name!r} has no cost weights to set (--option "
                         f"{name}.weights.FIELD)")
    known = {f.name for f in dataclasses.fields(base)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ValueError(f"agent {name!r}: unknown weight field(s) {unknown}; known: "
                         f"{', '.join(sorted(known))}")
    return {**rest, "weights": dataclasses.replace(base, **fields)}


def _check_model_file(agent: str, path: str) -> None:
    """A saved SB3 model is a zip archive named ``*.zip`` (the suffix may be left out)."""
    p = Path(path)
    if p.is_dir():
        _fail(f"--model for {agent}: {path!r} is a folder, not a saved model (.zip)")
    if p.is_file():
        if p.suffix != ".zip":
            _fail(f"--model for {agent}: {path!r} is not a saved model (expected a .zip "
                  "written by scripts/train_rl.py)")
        if not zipfile.is_zipfile(p):
            _fail(f"--model for {agent}: {path!r} is not a zip archive (not a saved model)")
        return
    z = p.with_name(p.name + ".zip")
    if not z.is_file():
        _fail(f"--model for {agent}: file {path!r} not found")
    if not zipfile.is_zipfile(z):
        _fail(f"--model for {agent}: {str(z)!r} is not a zip archive (not a saved model)")


def _model_scenario(path: str) -> Scenario | None:
    """The scenario recorded in a model's JSON sidecar (``train_rl`` writes it), if any."""
    from agents.rl.policy import model_paths

    meta_path = model_paths(path)[2]
    if not meta_path.is_file():
        return None
    try:
        meta = json.loads(meta_path.read_text())
        data = meta["scenario"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    try:
        return Scenario.from_dict(data, source=str(meta_path))
    except (ValueError, TypeError, KeyError) as exc:
        _fail(f"--model: the scenario recorded in {str(meta_path)!r} is invalid: {exc}")


def build_parser(prog: str | None = None) -> ArgumentParser:
    """The argument parser of :func:`main`."""
    import agents

    names = agents.available()
    p = ArgumentParser(
        prog=prog,
        description="Run controllers in the robotenv environment and report metrics, tables "
        "and figures. Each finished episode is stored in --out at once; the summary "
        "(summary.json, summary.md, episodes.csv, figures/) covers every finished episode in "
        "--out with this run's scenario, steps and reset options, including those of earlier "
        "runs with other agents or seeds. Only files this tool wrote (listed in "
        "--out/.robotenv-manifest.json) are ever replaced or removed. Exit codes: 0 ok, "
        "1 an episode failed, 2 bad usage, 130/143 interrupted (SIGINT/SIGTERM).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--agent", nargs="+", required=True, metavar="NAME",
                   help=f"one or more of: {', '.join(names)} (pso, mopso, ws also as "
                   "NAME:paper, the paper's formulation: docs/variants.md); or 'all' "
                   "(every agent that can be built; ppo/sac/td3 only with --model NAME=PATH)")
    p.add_argument("--scenario", default=None,
                   help=f"preset ({', '.join(preset_names())}) or a .toml file (default: the "
                   "scenario an RL --model was trained on, recorded in its .json, else 'paper')")
    p.add_argument("--seeds", default="0", help="seeds: '0-19', '0,3,5' or '0-3,7'")
    p.add_argument("--max-episodes", type=int, default=MAX_EPISODES,
                   help="refuse to start more episodes (agents x seeds) than this")
    p.add_argument("--steps", type=int, default=None,
                   help="episode length in steps (default: the scenario's)")
    p.add_argument("--out", default=None,
                   help="output folder (default: results/<timestamp>/); files of other runs and "
                   "files the tool did not write are kept")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished episodes in --out whose key (agent, options, "
                   "scenario hash, seed, steps, reset options) matches; run only the rest "
                   "(without it, matching episodes are run again and replaced)")
    p.add_argument("--fail-fast", action="store_true",
                   help="stop at the first failing episode (default: record it as failed, "
                   "run the others, exit 1 at the end)")
    p.add_argument("--workers", type=int, default=1, help="episodes run in parallel processes")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="'process' (local processes) or 'ray' (Ray tasks; pip install ray)")
    p.add_argument("--ray-address", default=None,
                   help="address of a running Ray cluster (default: start a local one)")
    anim = p.add_mutually_exclusive_group()
    anim.add_argument("--gif", action="store_true", help="animate one episode per agent (GIF)")
    anim.add_argument("--video", action="store_true",
                      help="animate one episode per agent (MP4; needs imageio-ffmpeg)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--settling-time", type=float, default=None,
                   help="settling time [s] for the settled metrics (default: 10%% of the "
                   "episode)")
    p.add_argument("--option", action="append", default=None, metavar="AGENT.OPTION=VALUE",
                   help="a controller option for one agent, e.g. pso.horizon=15 or "
                   "pso.weights.arc_follow=0.5 (repeatable; values are Python literals; "
                   "part of the episodes' resume key)")
    p.add_argument("--model", action="append", default=None, metavar="[NAME=]PATH",
                   help="saved policy of an RL agent (ppo, sac, td3); NAME=PATH with --agent "
                   "all or several RL agents")
    for k, h in (("start-noise", "std of the start position offset [m]"),
                 ("heading-noise", "half-width of the start heading offset [rad]"),
                 ("phase-noise", "half-width of the leader phase offset [rad]")):
        p.add_argument(f"--{k}", type=float, default=0.0, help=f"env.reset option: {h}")
    from harness import suite_cli

    suite_cli.add_arguments(p)  # --suite, --sweep, --reset-noise, --disturbance
    p.add_argument("--paper", action="store_true",
                   help="reproduce the paper instead (harness.paper; its own options: "
                   "--out --scenario --seeds --start-noise --heading-noise --phase-noise "
                   "--steps --workers --agents --gif --quiet --resume)")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no table")
    p.add_argument("--json", action="store_true",
                   help="print the summary as JSON on stdout (and nothing else there)")
    return p


@dataclass(frozen=True)
class _Plan:
    """Everything checked, ready to run."""

    agents: list[str]
    """Agents to run, in order."""
    options: dict[str, dict[str, Any]]
    """Controller options per agent."""
    skipped: dict[str, str]
    """Agents left out of ``all`` and why."""
    scenario: Scenario
    """The scenario."""
    seeds: list[int]
    """The seeds."""
    folder: OutputFolder
    """The (checked, writable) output folder."""
    warnings: list[str]
    """One-line warnings to show."""


def _plan(args: argparse.Namespace, parser: ArgumentParser, single: bool = True) -> _Plan:
    """Check every argument before anything runs; exit 2 with one line on the first bad one.

    ``single``: a run on the one scenario (not a suite or sweep): every agent is built on it.
    """
    import agents

    names = agents.available()
    warnings: list[str] = []
    unknown = []
    for a in args.agent:
        if a == "all":
            continue
        try:
            agents.resolve(a)  # "mopso" or "mopso:paper"
        except ValueError:
            unknown.append(a)
    if unknown:
        parser.error(f"unknown agent(s) {', '.join(map(repr, unknown))}; valid: "
                     f"{', '.join(names)}, all")
    use_all = "all" in args.agent
    explicit = [a for a in dict.fromkeys(args.agent) if a != "all"]
    seeds = check_run_args(parser, args, n_agents=len(names) if use_all else len(explicit))
    if args.settling_time is not None and not (
        math.isfinite(args.settling_time) and args.settling_time >= 0
    ):
        parser.error(f"--settling-time must be a number >= 0, got {args.settling_time}")
    for k in ("start_noise", "heading_noise", "phase_noise"):
        v = getattr(args, k)
        if not (math.isfinite(v) and 0 <= v <= MAX_MAGNITUDE):
            parser.error(f"--{k.replace('_', '-')} must be a number >= 0 (at most "
                         f"{MAX_MAGNITUDE:g}), got {v}")
    if args.backend == "ray":
        try:
            import_ray()
        except ImportError as exc:
            parser.error(str(exc))
    if args.video:
        try:
            import imageio  # noqa: F401
        except ImportError:
            parser.error("--video needs imageio and ffmpeg: pip install imageio imageio-ffmpeg "
                         "(or use --gif)")
    try:
        bare, named = _parse_models(args.model)
        extra = parse_agent_options(args.option)
    except ValueError as exc:
        parser.error(str(exc))
    runs = set(explicit) | (set(names) if use_all else set())
    strange = sorted(set(extra) - runs)
    if strange:
        parser.error(f"--option for agent(s) {strange} not named in --agent "
                     f"({', '.join(args.agent)})")
    if bare is not None:
        rl_named = [a for a in explicit if a.partition(":")[0] in RL_AGENTS]
        if not rl_named:
            parser.error("a bare --model PATH needs an RL agent named in --agent (ppo, sac, "
                         "td3); with --agent all give --model ppo=PATH")
        named.update(dict.fromkeys(rl_named, bare))
    for a, path in named.items():
        _check_model_file(a, path)
    # the scenario: as given, else the one the (first) RL model was trained on
    model_sc = {a: _model_scenario(path) for a, path in named.items()}
    if args.scenario is None:
        trained = [(a, s) for a, s in model_sc.items() if s is not None]
        sc = trained[0][1] if trained else get_scenario("paper")
        for a, s in trained[1:]:
            if s.to_toml() != sc.to_toml():
                warnings.append(f"warning: --model for {a} was trained on {s.name!r}, the run "
                                f"uses {sc.name!r} (the first model's); give --scenario")
    else:
        try:
            sc = get_scenario(args.scenario)
        except (ValueError, OSError) as exc:
            parser.error(str(exc))
        except Exception as exc:  # noqa: BLE001 - a malformed file: one line, not a traceback
            parser.error(f"--scenario {args.scenario!r} cannot be loaded: "
                         f"{type(exc).__name__}: {exc}")
        for a, s in model_sc.items():
            if s is not None and s.to_toml() != sc.to_toml():
                warnings.append(f"warning: --model for {a} was trained on scenario {s.name!r}, "
                                f"evaluated on {sc.name!r} as --scenario says")
    chosen: list[str] = []
    options: dict[str, dict[str, Any]] = {}
    skipped: dict[str, str] = {}
    for name in (names if use_all else explicit):
        base = name.partition(":")[0] if name not in names else name
        opts = {"model": named[name]} if name in named else {}
        opts.update(extra.get(name, {}))
        try:
            cls, _ = agent_class(base)
        except Exception as exc:  # noqa: BLE001 - any import failure is reported by name
            msg = (f"its module ({agents.target(base)}) cannot be imported: "
                   f"{type(exc).__name__}: {exc}")
            if use_all and name not in explicit:
                skipped[name] = msg
                continue
            parser.error(f"agent {name!r} cannot be loaded: {msg}")
        missing = [o for o in _required_options(cls) if o not in opts]
        if base in RL_AGENTS and "model" not in opts:
            missing = sorted(set(missing) | {"model"})
        if missing:
            if use_all and name not in explicit:
                skipped[name] = f"needs {', '.join(missing)} (give --model {name}=PATH)"
                continue
            parser.error(f"agent {name!r} needs {', '.join('--' + m for m in missing)} "
                         "(--model PATH: a saved policy)")
        try:
            inspect.signature(cls).bind(sc, **opts)
        except TypeError as exc:
            parser.error(f"agent {name!r}: bad options {sorted(opts)}: {exc}")
        if "weights" in opts:
            try:
                opts = _agent_weights(name, sc, opts)
            except (ValueError, TypeError) as exc:
                parser.error(f"--option: {exc}")
        if single or (use_all and name not in explicit) or opts or name not in names:
            # build it once now: 'all' means every agent that can be built here, a --model
            # must load, a variant must be known, and an agent must accept the scenario
            # (mopso needs two robots) before the first episode
            try:
                agents.make(name, sc, **opts)
            except Exception as exc:  # noqa: BLE001
                why = f"{type(exc).__name__}: {exc}"
                if use_all and name not in explicit:
                    skipped[name] = f"cannot be built: {why}"
                    continue
                if isinstance(exc, ValueError) and "model" not in opts:
                    _fail(f"agent {name!r} cannot run on scenario {sc.name!r}: {exc}")
                what = f"--model {opts['model']!r}" if "model" in opts else "it"
                _fail(f"agent {name!r}: {what} cannot be loaded: {why}")
        chosen.append(name)
        if opts:
            options[name] = opts
    if not chosen:
        parser.error(f"no agent can run; skipped: {skipped}")
    out = args.out if args.out is not None else Path("results") / datetime.now().strftime(
        "%Y%m%d-%H%M%S"
    )
    try:
        folder = OutputFolder(out)  # an empty --out is refused there, not the default
    except OutputError as exc:
        _fail(str(exc))
    return _Plan(chosen, options, skipped, sc, seeds, folder, warnings)


def _run(argv: list[str], prog: str | None) -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    from harness import suite_cli

    suite = suite_cli.plan(args, parser)  # before _plan makes the output folder
    plan = _plan(args, parser, single=not suite.is_suite)

    def say(*a: Any) -> None:  # --quiet keeps the warnings (damaged or unreadable files)
        if not args.quiet or str(a[0] if a else "").startswith("warning:"):
            print(*a, file=sys.stderr)

    for w in plan.warnings:
        print(w, file=sys.stderr)
    for name, why in plan.skipped.items():
        say(f"skipping {name}: {why}")
    reset_options = suite.reset_options
    if suite.is_suite:
        return suite_cli.run(args, plan, suite, say)
    try:
        res = evaluate(
            plan.agents, plan.scenario, plan.seeds, out=plan.folder, steps=args.steps,
            options=plan.options, reset_options=reset_options, workers=args.workers,
            backend=args.backend, ray_address=args.ray_address,
            settling_time=args.settling_time, figures=not args.no_figures,
            animation="gif" if args.gif else "mp4" if args.video else None,
            skipped=plan.skipped, progress=not args.quiet and sys.stderr.isatty(),
            resume=args.resume, fail_fast=args.fail_fast, say=say,
        )
    except OutputError as exc:
        _fail(str(exc))
    except OSError as exc:  # the disk failed under us: finished episodes are on disk already
        print(f"error: writing to {str(plan.folder.path)!r} failed: {exc}; the episodes that "
              "finished are kept (run again with --resume)", file=sys.stderr)
        return 1
    finally:
        plan.folder.close()
    n = res.summary.get("episodes", 0)
    if res.interrupted is not None:
        print(f"interrupted by {res.interrupted}: {res.finished + res.reused} of {res.planned} "
              f"episodes finished; summary of the {n} in {str(res.out)!r} written; "
              "run again with --resume to finish", file=sys.stderr)
        return res.exit_code
    if args.json:
        print(json.dumps(res.summary, indent=2))
    elif not args.quiet:
        print(_table(res.summary))
    if res.failed:
        print(f"error: {res.failed} of {res.planned} episode(s) failed (status 'failed' in "
              f"{str(res.out / 'episodes.csv')!r})", file=sys.stderr)
    else:
        say(f"wrote {res.out}")
    return res.exit_code


def _table(summary) -> str:
    from harness.report import summary_table

    return summary_table(summary)


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """The command line (see the module docstring); returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        with interrupts():
            if "--paper" in argv:
                from harness.paper import main as paper_main

                return paper_main([a for a in argv if a != "--paper"], prog=prog)
            return _run(argv, prog)
    except Interrupted as exc:
        print(f"interrupted by {exc}; episodes that finished are kept in --out (run again "
              "with --resume)", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main(prog="python -m harness.cli"))
