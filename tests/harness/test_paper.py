"""The paper reproduction: paper.md with Table 1, figures and every claim as a check."""

import json

import pytest

from harness import paper
from harness.cli import main as evaluate_main


def test_reproduce_writes_paper_md(tmp_path):
    out = tmp_path / "paper"
    # 900 steps reach past the first crossing of the paper scenario (t = 78.5 s)
    rc = paper.main(["--out", str(out), "--seeds", "0", "--steps", "900", "--workers", "1",
                     "--agents", "pso", "tracker", "--quiet"])
    assert rc == 0
    text = (out / "paper.md").read_text()
    assert "## Table 1" in text and "< 4 ms" in text
    assert "![pso](figures/pso.png)" in text
    checks = json.loads((out / "paper.json").read_text())["checks"]
    assert len(checks) == 10
    assert {c["verdict"] for c in checks} <= {"holds", "does not hold", "not measured"}
    by_claim = {c["claim"]: c for c in checks}
    # mopso/ws were not requested: their claims cannot be measured, and say so
    mopso = [c for c in checks if c["claim"].startswith("MOPSO-NMPC: both")][0]
    assert mopso["verdict"] == "not measured" and "not run" in mopso["measured"]
    slow = [c for c in checks if c["claim"].startswith("PSO-NMPC: at the crossing")][0]
    assert slow["verdict"] in ("holds", "does not hold") and "crossings" in slow["measured"]
    assert by_claim  # every claim is named
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["agents"]) == {"pso", "tracker"}


def test_claims_before_the_crossing_are_not_measured(tmp_path):
    _, checks = paper.reproduce(tmp_path / "p", seeds=(0,), steps=20, workers=1,
                                agents_=("pso",), quiet=True)
    slow = [c for c in checks if c.claim.startswith("PSO-NMPC: at the crossing")][0]
    assert slow.verdict == "not measured" and "no crossing" in slow.measured


def test_evaluate_paper_flag_delegates(tmp_path):
    out = tmp_path / "via-evaluate"
    assert evaluate_main(["--paper", "--out", str(out), "--steps", "5", "--workers", "1",
                          "--agents", "tracker", "--quiet"]) == 0
    assert (out / "paper.md").exists()


@pytest.mark.parametrize("argv, fragment", [
    (["--agents", "nope"], "unknown agent"),
    (["--seeds", "3-1"], "runs backwards"),
    (["--steps", "0"], "--steps must be >= 1"),
])
def test_bad_arguments(argv, fragment, capsys, tmp_path):
    with pytest.raises(SystemExit):
        paper.main(argv + ["--out", str(tmp_path / "x")])
    assert fragment in capsys.readouterr().err
