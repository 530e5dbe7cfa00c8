"""``scripts/evaluate.py --option AGENT.OPTION=VALUE``: controller options from the command line."""

import json

import pytest

from agents.mpc.problem import PAPER_WEIGHTS, MPCWeights
from harness.cli import _agent_weights, main, parse_agent_options
from robotenv.scenario import get_scenario

BASE = ["--scenario", "paper-fast", "--steps", "3", "--quiet", "--no-figures"]


def test_parse():
    got = parse_agent_options(["pso.horizon=15", "pso.weights.arc_follow=0.5",
                               "ws.coordination=lanes", "mopso:paper.priority=(1, 0)",
                               "pso.weights.detour=1"])
    assert got == {"pso": {"horizon": 15, "weights": {"arc_follow": 0.5, "detour": 1}},
                   "ws": {"coordination": "lanes"}, "mopso:paper": {"priority": (1, 0)}}
    assert parse_agent_options(None) == {}


@pytest.mark.parametrize("value,match", [
    ("pso", "must look like AGENT.OPTION=VALUE"),
    ("pso.horizon", "must look like AGENT.OPTION=VALUE"),
    ("pso.horizon=", "must look like AGENT.OPTION=VALUE"),
    ("=3", "must look like AGENT.OPTION=VALUE"),
    ("pso.weights=1", "give weight fields one by one"),
    ("pso.weights.a.b=1", "expected AGENT.weights.FIELD=VALUE"),
    ("pso.swarm.size=1", "nested options other than weights.FIELD"),
])
def test_parse_errors(value, match):
    with pytest.raises(ValueError, match=match):
        parse_agent_options([value])


def test_weights_start_from_the_agents_own():
    sc = get_scenario("paper-fast")
    w = _agent_weights("pso", sc, {"weights": {"arc_follow": 0.5}})["weights"]
    assert isinstance(w, MPCWeights) and w.arc_follow == 0.5
    assert w.side_room is not None  # the controller's own default was kept, not None
    paper = _agent_weights("pso:paper", sc, {"weights": {"arc_follow": 0.5}})["weights"]
    assert paper.detour == PAPER_WEIGHTS.detour == 0.0 and paper.arc_follow == 0.5
    assert _agent_weights("pso", sc, {"horizon": 12}) == {"horizon": 12}
    with pytest.raises(ValueError, match=r"unknown weight field\(s\) \['arc_folow'\]"):
        _agent_weights("pso", sc, {"weights": {"arc_folow": 0.5}})
    with pytest.raises(ValueError, match="has no cost weights"):
        _agent_weights("tracker", sc, {"weights": {"x": 1}})


def test_options_reach_the_controller_and_the_key(tmp_path):
    out = tmp_path / "out"
    assert main(["--agent", "pso", "--option", "pso.weights.arc_follow=0.5",
                 "--option", "pso.n_particles=16", *BASE, "--out", str(out)]) == 0
    (rec,) = (out / "episodes").glob("*.json")
    opts = json.loads(rec.read_text())["key"]["options"]
    assert opts["n_particles"] == 16 and "arc_follow=0.5" in opts["weights"]
    plain = tmp_path / "plain"
    assert main(["--agent", "pso", *BASE, "--out", str(plain)]) == 0
    (rec2,) = (plain / "episodes").glob("*.json")
    assert json.loads(rec2.read_text())["key"]["options"] == {}


@pytest.mark.parametrize("argv,match", [
    (["--agent", "pso", "--option", "ws.horizon=8"],
     "--option for agent(s) ['ws'] not named in --agent (pso)"),
    (["--agent", "all", "--option", "nope.horizon=8"],
     "--option for agent(s) ['nope'] not named in --agent (all)"),
    (["--agent", "pso", "--option", "pso.horizn=8"], "agent 'pso': bad options ['horizn']"),
    (["--agent", "pso", "--option", "pso.weights.nope=1"],
     "--option: agent 'pso': unknown weight field(s) ['nope']"),
    (["--agent", "pso", "--option", "pso.horizon=-3"], "horizon"),
    (["--agent", "pso", "--option", "pso"], "--option must look like"),
])
def test_bad_options_stop_before_any_episode(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    try:
        code = main(argv + BASE + ["--out", str(out)])
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err, err
    assert not out.exists()
