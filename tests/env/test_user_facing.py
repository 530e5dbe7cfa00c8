"""The renderer (artists reused, contacts flagged, headless warning) and commented TOML files."""

import sys

import numpy as np
import pytest

import robotenv
from robotenv.scenario import Disturbances, Obstacle, Scenario, load_scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _moving_scenario() -> Scenario:
    sc = robotenv.get_scenario("paper-fast")
    return sc.replace(
        obstacles=sc.obstacles + (Obstacle(x=0.0, y=-0.6, radius=0.08, motion="line", vx=0.1,
                                           vy=0.0, travel=0.5),),
        disturbances=Disturbances(obs_noise=0.01, delay_steps=2),
    )


@pytest.mark.parametrize("name", ["paper", "ring-3", "single", "suite:v1/train/2"])
def test_commented_toml_reads_back_the_same(name):
    sc = robotenv.get_scenario(name)
    text = sc.to_toml(comments=True)
    assert Scenario.from_dict(tomllib.loads(text)) == sc
    assert tomllib.loads(text) == tomllib.loads(sc.to_toml())
    assert "#" not in sc.to_toml()  # the canonical text (hashes, episode records) is unchanged


def test_saved_file_comments_every_field(tmp_path):
    sc = _moving_scenario()
    p = tmp_path / "s.toml"
    sc.save(p)
    assert load_scenario(p) == sc
    lines = p.read_text().splitlines()
    keys = [ln.split(" = ")[0] for ln in lines if " = " in ln and not ln.startswith("#")]
    commented = {ln[2:].split(":")[0] for ln in lines if ln.startswith("# ")}
    first_seen = list(dict.fromkeys(keys))
    missing = [k for k in first_seen if k not in commented]
    assert not missing, missing
    assert "# dt: Sampling time [s]" in p.read_text()
    assert "# travel: Length of a" in p.read_text()
    assert "# delay_steps:" in p.read_text()


def test_human_render_warns_without_a_window(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    env = robotenv.parallel_env(scenario="paper-fast", render_mode="human")
    with pytest.warns(RuntimeWarning, match="cannot open a window"):
        env.reset(seed=0)
    env.close()


def test_renderer_flags_contacts_and_keeps_artists():
    from robotenv.rendering import Renderer

    sc = robotenv.get_scenario("paper-fast")
    lp = robotenv.leaders.LeaderParams(sc.leaders)
    r = Renderer(sc, title="test")
    ref = np.zeros((2, 2))
    apart = r.draw(np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]), ref, 0.0, lp)
    n_artists = len(r.ax.lines) + len(r.ax.patches)
    touching = r.draw(np.array([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]]), ref, 0.1, lp)
    assert len(r.ax.lines) + len(r.ax.patches) == n_artists  # moved, not redrawn
    assert "CONTACT" in r._title.get_text() and r._contacts
    red = lambda img: ((img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)).sum()  # noqa: E731
    assert red(touching) > red(apart)
    assert apart.shape == touching.shape and apart.dtype == np.uint8
    r.close()


def test_scene_limits_hold_paths_and_obstacles():
    from robotenv.rendering import scene_limits

    sc = _moving_scenario()
    (x0, x1), (y0, y1) = scene_limits(sc, points=np.array([[3.0, -2.0]]))
    assert x0 < -1.0 and x1 > 3.0 and y0 < -2.0 and y1 > 1.1
    assert np.isclose(x1 - x0, y1 - y0)  # square, for an equal aspect


@pytest.mark.parametrize("factory", [robotenv.parallel_env, robotenv.env])
def test_factories_have_the_env_parameters(factory):
    import inspect

    want = list(inspect.signature(robotenv.RobotTrackingEnv.__init__).parameters.values())[1:]
    got = list(inspect.signature(factory).parameters.values())
    assert [(p.name, p.default, str(p.annotation)) for p in got] == [
        (p.name, p.default, str(p.annotation)) for p in want]
    with pytest.raises(TypeError):
        factory(senario="paper-fast")  # a misspelt option fails at once
    e = factory(scenario="paper-fast", max_cycles=5)
    e.reset(seed=0)
    e.close()
