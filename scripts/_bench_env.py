"""Env step rate of robotenv beside PettingZoo MPE2's simple_spread, same agents, one process.

Run: ``python scripts/benchmark.py env [--steps N] [--repeats R] [--smoke]``. MPE2's
``simple_spread_v4`` is used (mpe2 >= 1.2 renamed it), else ``simple_spread_v3``; the one used
is printed. Actions are drawn in advance so that only ``step`` (and ``reset`` at episode ends)
is timed; rendering off.

Then the step rate with disturbances off against the code before disturbances and moving
obstacles existed (``--reference``, default commit 303c608; issue #10 item 5: the drop must stay
under 10 %): that commit's ``robotenv/`` is extracted with ``git archive`` into the temporary
folder (``robotenv-bench-ref-<sha>``, kept for the next run), and one child process per tree
(this one and the reference) measures the same scenario (``paper``) and steps, alternately
``--repeats`` times; the medians and their ratio are printed. Without git or without the
commit (a shallow clone) this part is skipped with a note.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a file: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _bench_cli import ArgumentParser, UserError, positive_int, run  # noqa: E402


def _rate(make_env, n_steps: int, seed: int = 0) -> float:
    env = make_env()
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    for i, a in enumerate(agents):  # the actions are drawn from the spaces' own generators
        env.action_space(a).seed(seed + i)
    acts = [{a: env.action_space(a).sample() for a in agents} for _ in range(256)]
    done = 0
    t0 = time.perf_counter()
    while done < n_steps:
        if not env.agents:
            env.reset()
        env.step(acts[done % 256])
        done += 1
    return n_steps / (time.perf_counter() - t0)


def simple_spread():
    """``(name, module)`` of MPE2's simple_spread: ``simple_spread_v4`` (mpe2 >= 1.2), else v3."""
    try:
        import mpe2
    except ImportError:
        raise UserError('mpe2 is not installed: pip install "robotenv[bench]"') from None
    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            return name, importlib.import_module(f"mpe2.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"mpe2.{name}":
                raise
    version = getattr(mpe2, "__version__", "?")
    raise UserError(
        f"mpe2 {version} has neither simple_spread_v4 nor simple_spread_v3; "
        'install the tested version: pip install -c constraints.txt "robotenv[bench]"'
    )


ROOT = Path(__file__).resolve().parents[1]
REFERENCE = "303c608"
"""The last commit before disturbances and moving obstacles (issue #10 item 5's baseline)."""

_CHILD = r"""
import sys, time
tree = sys.argv[1]
sys.path.insert(0, tree)
import robotenv
if not robotenv.__file__.startswith(tree):
    raise SystemExit(f"robotenv imported from {robotenv.__file__}, not from {tree}")
env = robotenv.parallel_env(scenario=sys.argv[2], collision_mode="continue")
env.reset(seed=0)
agents = list(env.possible_agents)
for i, a in enumerate(agents):
    env.action_space(a).seed(i)
acts = [{a: env.action_space(a).sample() for a in agents} for _ in range(256)]

def rate(n):
    done = 0
    t0 = time.perf_counter()
    while done < n:
        if not env.agents:
            env.reset()
        env.step(acts[done % 256])
        done += 1
    return n / (time.perf_counter() - t0)

rate(int(sys.argv[3]))  # warm-up (compilation, caches)
print("ready", flush=True)
for line in sys.stdin:
    print(rate(int(line)), flush=True)
"""


def _reference_tree(ref: str) -> tuple[Path | None, str]:
    """``ref``'s ``robotenv/`` extracted, or None and the reason it cannot be.

    Extracted once per commit and kept in the temporary folder, so that the next run reuses it
    and its numba cache.
    """
    git = shutil.which("git")
    if git is None:
        return None, "git is not installed"
    if not (ROOT / ".git").exists():
        return None, f"{ROOT} is not a git checkout"
    sha = subprocess.run([git, "-C", str(ROOT), "rev-parse", "--verify", "--quiet",
                          f"{ref}^{{commit}}"], capture_output=True, text=True)
    if sha.returncode != 0:
        return None, (f"commit {ref} is not in this clone (a shallow clone? git fetch "
                      "--unshallow brings it)")
    dest = Path(tempfile.gettempdir()) / f"robotenv-bench-ref-{sha.stdout.strip()}"
    if (dest / ".complete").is_file():
        return dest, ""
    arch = subprocess.run([git, "-C", str(ROOT), "archive", ref, "robotenv"],
                          capture_output=True)
    if arch.returncode != 0:
        return None, f"git archive {ref} robotenv failed: {arch.stderr.decode().strip()}"
    tmp = Path(tempfile.mkdtemp(prefix=dest.name + ".", dir=dest.parent))
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=arch.stdout, check=True)
    (tmp / ".complete").write_text(ref + "\n")
    try:
        tmp.rename(dest)
    except OSError:  # another run got there first
        shutil.rmtree(tmp, ignore_errors=True)
    return dest, ""


class _Child:
    """A process that steps one tree's env on demand: ``rate(n)`` -> steps/s."""

    def __init__(self, tree: Path, scenario: str, warmup: int):
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _CHILD, str(tree), scenario, str(warmup)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env=env, cwd=tree,
        )
        line = self.proc.stdout.readline().strip()
        if line != "ready":
            err = self.proc.stderr.read()
            self.close()
            raise RuntimeError(f"the env of {tree} did not start: {line} {err[-2000:]}")

    def rate(self, n: int) -> float:
        self.proc.stdin.write(f"{n}\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def compare_to_reference(ref: str, scenario: str, steps: int, repeats: int,
                         warmup: int) -> int:
    """Print this tree's and ``ref``'s step rates (disturbances off) and their ratio."""
    print()
    print(f"robotenv step rate with disturbances off vs commit {ref} (before disturbances and "
          f"moving obstacles): '{scenario}', {steps} steps x {repeats} alternating runs, one "
          "process per tree")
    tree, why = _reference_tree(ref)
    if tree is None:
        print(f"  skipped: {why}")
        return 0
    children = []
    try:
        children.append(_Child(ROOT, scenario, warmup))
        children.append(_Child(tree, scenario, warmup))
        now, old = [], []
        for _ in range(repeats):
            now.append(children[0].rate(steps))
            old.append(children[1].rate(steps))
    finally:
        for c in children:
            c.close()
    mn, mo = statistics.median(now), statistics.median(old)
    print(f"{'tree':32s} {'steps/s':>10s} {'min':>10s} {'max':>10s}")
    print(f"{'this tree':32s} {mn:10.0f} {min(now):10.0f} {max(now):10.0f}")
    print(f"{'commit ' + ref:32s} {mo:10.0f} {min(old):10.0f} {max(old):10.0f}")
    print(f"ratio this / {ref}: {mn / mo:.3f} (change {100 * (mn / mo - 1):+.1f} %; target: "
          "a drop of less than 10 %)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table; returns 0."""
    p = ArgumentParser(prog="benchmark.py env", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=positive_int, default=20000, help="steps per measurement")
    p.add_argument("--repeats", type=positive_int, default=5,
                   help="alternating measurements per env")
    p.add_argument("--agents", type=int, default=2, choices=(2, 3, 4),
                   help="number of agents (robots): the paper scenario, ring-3 or ring-4")
    p.add_argument("--reference", default=REFERENCE, metavar="COMMIT",
                   help="compare the step rate with this commit's robotenv (disturbances off)")
    p.add_argument("--no-reference", action="store_true", help="skip that comparison")
    p.add_argument("--smoke", action="store_true",
                   help="a second of work (200 steps, 1 repeat): checks it runs, not its speed")
    args = p.parse_args(argv)
    warmup = 500
    if args.smoke:
        args.steps, args.repeats, warmup = 200, 1, 20

    import robotenv

    scenario = "paper" if args.agents == 2 else f"ring-{args.agents}"
    if scenario not in robotenv.preset_names():
        raise UserError(f"--agents {args.agents}: no preset {scenario!r}")

    def ours():
        return robotenv.parallel_env(scenario=scenario, collision_mode="continue")

    spread_name, spread = simple_spread()
    print(f"MPE2: mpe2 {importlib.metadata.version('mpe2')} {spread_name}")

    def mpe():
        return spread.parallel_env(N=args.agents, continuous_actions=True, max_cycles=10**9)

    r_ours, r_mpe = [], []
    _rate(ours, warmup)
    _rate(mpe, warmup)  # warm up both
    for _ in range(args.repeats):  # alternate so machine noise hits both alike
        r_ours.append(_rate(ours, args.steps))
        r_mpe.append(_rate(mpe, args.steps))
    mo, mm = statistics.median(r_ours), statistics.median(r_mpe)
    print(
        f"parallel env step rate, {args.agents} agents, {args.steps} steps x {args.repeats} "
        "alternating runs (median [min, max])"
    )
    print(f"{'env':32s} {'steps/s':>10s} {'min':>10s} {'max':>10s}")
    print(f"{'robotenv ' + scenario:32s} {mo:10.0f} {min(r_ours):10.0f} {max(r_ours):10.0f}")
    print(f"{'mpe2 ' + spread_name:32s} {mm:10.0f} {min(r_mpe):10.0f} {max(r_mpe):10.0f}")
    print(f"ratio robotenv / simple_spread: {mo / mm:.2f}x (target >= 3x)")
    if not args.no_reference:
        compare_to_reference(args.reference, "paper", args.steps, args.repeats, warmup)
    return 0


if __name__ == "__main__":
    raise SystemExit(run("benchmark.py env", main, None))
