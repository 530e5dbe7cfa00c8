"""Episode-by-episode comparison of two evaluation runs: did a change help, or is it noise?

A change to a controller (an option, a default) perturbs the crowded encounters of a suite, so
episodes cross the success bars both ways; the raw difference of two success counts mixes
what a change does with that churn. :func:`compare_runs` pairs the episodes of a *base* and a
*candidate* output folder that ran the same task (agent, scenario and its TOML hash, seed,
steps, reset options; the code and the agent options may differ: they are what is compared),
judges both with the same :class:`~harness.criteria.SuccessCriteria`, and reports per agent:
successes, the episodes *mended* (fail -> pass) and *broken* (pass -> fail), the exact
two-sided sign test (McNemar) on those discordant pairs, and the mean paired change of the
worst robot's settled RMSE with a bootstrap interval. Folders are only read, never locked or
written (a run may still be going on in them: its finished episodes are used).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.criteria import SuccessCriteria
from harness.stats import bootstrap_ci
from harness.storage import read_record
from robotenv.metrics import Episode

__all__ = ["AgentComparison", "Comparison", "PairedEpisode", "compare_runs", "format_markdown",
           "run_episodes", "sign_test"]

PAIR_FIELDS = ("agent", "scenario", "scenario_sha256", "seed", "steps", "reset_options")
"""Key fields two episodes must share to be a pair (``code`` and ``options`` may differ)."""


@dataclass(frozen=True)
class PairedEpisode:
    """One task run by both folders, judged alike."""

    agent: str
    """Agent name."""
    scenario: str
    """Scenario name."""
    seed: int
    """Episode seed."""
    base_success: bool
    """Success of the base run's episode."""
    cand_success: bool
    """Success of the candidate run's episode."""
    base_causes: tuple[str, ...]
    """Failure causes of the base episode (:data:`harness.criteria.CAUSES`)."""
    cand_causes: tuple[str, ...]
    """Failure causes of the candidate episode."""
    base_rmse_m: float
    """Worst robot's settled RMSE of the base episode [m]."""
    cand_rmse_m: float
    """Worst robot's settled RMSE of the candidate episode [m]."""
    base_standstill_s: float
    """Longest standstill of the base episode [s]."""
    cand_standstill_s: float
    """Longest standstill of the candidate episode [s]."""
    folder: int = 0
    """Index of the (base, candidate) folder pair it came from."""

    @property
    def change(self) -> str:
        """``"mended"``, ``"broken"`` or ``"same"`` (the verdict did not change)."""
        if self.cand_success and not self.base_success:
            return "mended"
        if self.base_success and not self.cand_success:
            return "broken"
        return "same"


@dataclass(frozen=True)
class AgentComparison:
    """One agent's paired figures."""

    agent: str
    """Agent name."""
    n: int
    """Paired episodes."""
    base_successes: int
    """Successes of the base run over the pairs."""
    cand_successes: int
    """Successes of the candidate run over the pairs."""
    mended: int
    """Episodes failing in the base run and passing in the candidate."""
    broken: int
    """Episodes passing in the base run and failing in the candidate."""
    p_value: float
    """Exact two-sided sign test on ``mended`` against ``broken`` (McNemar); 1 without any."""
    changed: int
    """Pairs whose worst-robot settled RMSE differs at all (the change reached them)."""
    d_rmse_mean_m: float
    """Mean paired change of the worst robot's settled RMSE, candidate minus base [m]."""
    d_rmse_ci95_m: tuple[float, float]
    """Bootstrap 95 % interval of :attr:`d_rmse_mean_m` (seeded, over the pairs) [m]."""


@dataclass(frozen=True)
class Comparison:
    """The paired comparison of one or more (base, candidate) folder pairs."""

    folders: tuple[tuple[str, str], ...]
    """The (base, candidate) folders, in order."""
    agents: tuple[AgentComparison, ...]
    """Per agent, sorted by name."""
    pairs: tuple[PairedEpisode, ...]
    """Every paired episode."""
    unpaired: tuple[int, int]
    """Finished episodes of the base / candidate folders without a partner."""
    criteria: SuccessCriteria = field(default_factory=SuccessCriteria)
    """The success criteria both sides were judged with."""

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {
            "folders": [list(p) for p in self.folders],
            "criteria": self.criteria.describe(),
            "unpaired": {"base": self.unpaired[0], "candidate": self.unpaired[1]},
            "agents": [{**a.__dict__, "d_rmse_ci95_m": list(a.d_rmse_ci95_m)}
                       for a in self.agents],
            "changed_verdicts": [
                {**p.__dict__, "base_causes": list(p.base_causes),
                 "cand_causes": list(p.cand_causes), "change": p.change}
                for p in self.pairs if p.change != "same"],
        }


def sign_test(mended: int, broken: int) -> float:
    """Exact two-sided binomial test of ``mended`` against ``broken`` at p = 1/2."""
    for name, v in (("mended", mended), ("broken", broken)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name} must be an int >= 0, got {v!r}")
    n = mended + broken
    if n == 0:
        return 1.0
    k = min(mended, broken)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def _pair_key(key: Mapping[str, Any]) -> str:
    return json.dumps({f: key.get(f) for f in PAIR_FIELDS}, sort_keys=True)


def run_episodes(folder: str | Path) -> dict[str, Path]:
    """The finished episodes of an output folder: pair key -> trajectory file (read only)."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"run folder {str(root)!r} is not a folder")
    recs = sorted((root / "episodes").glob("*.json"))
    if not recs:
        raise ValueError(f"run folder {str(root)!r} has no episode records (episodes/*.json): "
                         f"is it an output folder of scripts/evaluate.py?")
    out: dict[str, Path] = {}
    for rec in recs:
        s = read_record(root, str(rec.relative_to(root)))
        if s is not None and s.ok:  # else damaged, being written or failed: not finished
            out[_pair_key(s.key)] = root / s.trajectory
    return out


def _judge(path: Path, criteria: SuccessCriteria) -> tuple[Episode, Any]:
    ep = Episode.from_npz(path)
    return ep, criteria.judge(ep)


def compare_runs(folders: Sequence[tuple[str | Path, str | Path]], *,
                 criteria: SuccessCriteria | None = None, agents: Iterable[str] | None = None,
                 seed: int = 0) -> Comparison:
    """Pair and judge the episodes of each (base, candidate) folder pair (module docstring).

    ``agents`` keeps only those agents; ``seed`` seeds the bootstrap intervals.
    """
    if not folders:
        raise ValueError("folders must hold at least one (base, candidate) pair")
    crit = criteria or SuccessCriteria()
    keep = None if agents is None else set(agents)
    pairs: list[PairedEpisode] = []
    unpaired = [0, 0]
    for f, (base, cand) in enumerate(folders):
        a, b = run_episodes(base), run_episodes(cand)
        if keep is not None:
            a = {k: v for k, v in a.items() if json.loads(k)["agent"] in keep}
            b = {k: v for k, v in b.items() if json.loads(k)["agent"] in keep}
        both = sorted(set(a) & set(b))
        unpaired[0] += len(set(a) - set(b))
        unpaired[1] += len(set(b) - set(a))
        for k in both:
            ep, va = _judge(a[k], crit)
            _, vb = _judge(b[k], crit)
            pairs.append(PairedEpisode(
                agent=ep.agent, scenario=ep.scenario, seed=ep.seed, base_success=va.success,
                cand_success=vb.success, base_causes=va.causes, cand_causes=vb.causes,
                base_rmse_m=va.worst_settled_rmse_m, cand_rmse_m=vb.worst_settled_rmse_m,
                base_standstill_s=va.longest_standstill_s,
                cand_standstill_s=vb.longest_standstill_s, folder=f))
    if keep is not None and not pairs:
        raise ValueError(f"no paired episode of agents {sorted(keep)} in these folders")
    rows = []
    for agent in sorted({p.agent for p in pairs}):
        ps = [p for p in pairs if p.agent == agent]
        d = np.array([p.cand_rmse_m - p.base_rmse_m for p in ps])
        finite = d[np.isfinite(d)]
        mended = sum(p.change == "mended" for p in ps)
        broken = sum(p.change == "broken" for p in ps)
        rows.append(AgentComparison(
            agent=agent, n=len(ps), base_successes=sum(p.base_success for p in ps),
            cand_successes=sum(p.cand_success for p in ps), mended=mended, broken=broken,
            p_value=sign_test(mended, broken), changed=int(np.sum(np.abs(finite) > 0)),
            d_rmse_mean_m=float(finite.mean()) if len(finite) else math.nan,
            d_rmse_ci95_m=bootstrap_ci(finite, seed=seed) if len(finite) else (math.nan,
                                                                                math.nan)))
    return Comparison(folders=tuple((str(a), str(b)) for a, b in folders), agents=tuple(rows),
                      pairs=tuple(pairs), unpaired=(unpaired[0], unpaired[1]), criteria=crit)


def _side(ok: bool, causes: tuple[str, ...], rmse: float, still: float) -> str:
    return f"{'ok' if ok else ','.join(causes)} (RMSE {rmse:.3f} m, standstill {still:.1f} s)"


def format_markdown(cmp: Comparison, *, list_changes: bool = True) -> str:
    """The comparison as a Markdown table, then (optionally) every changed verdict."""
    lines = ["# Paired comparison of evaluation runs", ""]
    for i, (a, b) in enumerate(cmp.folders):
        lines.append(f"- pair {i}: base `{a}`, candidate `{b}`")
    lines += [f"- unpaired finished episodes: base {cmp.unpaired[0]}, candidate "
              f"{cmp.unpaired[1]}", f"- success: {cmp.criteria.describe()}", "",
              "| agent | pairs | base successes | candidate successes | mended | broken | "
              "sign test p | RMSE changed | mean d RMSE [m] (95 % CI) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in cmp.agents:
        lo, hi = r.d_rmse_ci95_m
        lines.append(f"| {r.agent} | {r.n} | {r.base_successes} | {r.cand_successes} | "
                     f"{r.mended} | {r.broken} | {r.p_value:.3g} | {r.changed} | "
                     f"{r.d_rmse_mean_m:+.4f} ({lo:+.4f}, {hi:+.4f}) |")
    changes = [p for p in cmp.pairs if p.change != "same"]
    if list_changes and changes:
        lines += ["", "| change | agent | scenario | seed | base | candidate |",
                  "|---|---|---|---|---|---|"]
        for p in sorted(changes, key=lambda p: (p.change, p.agent, p.scenario, p.seed)):
            base = _side(p.base_success, p.base_causes, p.base_rmse_m, p.base_standstill_s)
            cand = _side(p.cand_success, p.cand_causes, p.cand_rmse_m, p.cand_standstill_s)
            lines.append(f"| {p.change} | {p.agent} | {p.scenario} | {p.seed} | {base} | "
                         f"{cand} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command line of ``scripts/compare_runs.py``. Exit codes: 0 ok, 2 bad input."""
    from harness.args import ArgumentParser, DefaultsHelpFormatter
    from robotenv.io import atomic_write_text

    p = ArgumentParser(
        prog=prog, description="Pair the episodes of a base and a candidate output folder of "
        "scripts/evaluate.py (same agent, scenario, seed, steps and reset options), judge both "
        "alike and print per agent: successes, mended and broken episodes, the sign test and "
        "the mean paired change of the worst robot's settled RMSE with a 95%% interval.",
        formatter_class=DefaultsHelpFormatter)
    p.add_argument("folders", nargs="+", metavar="BASE CAND",
                   help="one or more pairs of output folders: BASE CAND [BASE CAND ...]")
    p.add_argument("--agent", nargs="+", default=None, metavar="NAME",
                   help="only these agents (default: every agent both folders ran)")
    p.add_argument("--standstill-pace", type=float, default=None, metavar="F",
                   help="the success criteria's standstill pace (default: SuccessCriteria's)")
    p.add_argument("--no-list", action="store_true", help="omit the list of changed verdicts")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="also write the table to FILE (.md) and FILE's .json twin, atomically")
    p.add_argument("--json", action="store_true", help="print JSON instead of Markdown")
    args = p.parse_args(None if argv is None else list(argv))
    if len(args.folders) % 2:
        p.error(f"folders must come in (BASE, CAND) pairs, got {len(args.folders)} folders")
    try:
        crit = SuccessCriteria() if args.standstill_pace is None else SuccessCriteria(
            standstill_pace=args.standstill_pace)
        cmp = compare_runs(list(zip(args.folders[::2], args.folders[1::2], strict=True)),
                           criteria=crit, agents=args.agent)
    except (ValueError, OSError) as exc:
        p.error(str(exc))
    text = format_markdown(cmp, list_changes=not args.no_list)
    data = json.dumps(cmp.to_dict(), indent=1, sort_keys=True) + "\n"
    if args.out:
        out = Path(args.out)
        try:
            atomic_write_text(out, text)
            atomic_write_text(out.with_suffix(".json"), data)
        except OSError as exc:
            p.error(f"--out {str(out)!r}: {exc}")
    print(data if args.json else text, end="")
    return 0
