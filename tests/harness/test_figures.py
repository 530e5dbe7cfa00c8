"""Figures and animations of recorded episodes: 1, 2 and 3 robots, moving obstacles, fronts."""

import dataclasses

import numpy as np
import pytest

from harness import figures as fg
from harness.runner import run_episode
from robotenv import get_scenario
from robotenv.scenario import Obstacle


def _moving():
    sc = get_scenario("paper-fast")
    return sc.replace(name="moving", obstacles=sc.obstacles + (
        Obstacle(x=0.25, y=0.3, radius=0.1, motion="line", vx=0.0, vy=-0.2, travel=0.8),))


@pytest.fixture(scope="module")
def episodes():
    out = {name: run_episode("tracker", sc, 0, steps=40, warmup=False)
           for name, sc in (("single", "single"), ("pair", "paper-fast"), ("ring", "ring-3"),
                            ("moving", _moving()))}
    # fronts of a 3-objective run, synthetic (one large front among one-member ones)
    rng = np.random.default_rng(0)
    fronts = tuple(rng.random((k, 3)) for k in (1, 1, 12, 1, 5))
    out["fronts3"] = dataclasses.replace(
        out["ring"], agent="mopso", fronts=fronts, front_steps=np.array([2, 5, 9, 20, 30]),
        front_chosen=np.array([0, 0, 3, 0, 1]))
    out["fronts2"] = dataclasses.replace(
        out["pair"], agent="mopso", fronts=tuple(F[:, :2] for F in fronts),
        front_steps=np.array([2, 5, 9, 20, 30]), front_chosen=np.array([0, 0, 3, 0, 1]))
    return out


def test_contacts_are_found(episodes):
    ep = episodes["moving"]  # the tracker drives through the obstacle moving across its path
    hits = fg.contact_samples(ep)
    assert hits.shape == (41, 2) and hits.dtype == bool
    assert hits.any()


@pytest.mark.parametrize("name", ["single", "pair", "ring", "moving"])
def test_episode_and_comparison_figures_are_written(episodes, name, tmp_path):
    ep = episodes[name]
    p = fg.save_figure(fg.episode_figure(ep), tmp_path / "ep.png")
    q = fg.save_figure(fg.comparison_figure({"a": ep, "b": ep}), tmp_path / "cmp.png")
    for f in (p, q):
        assert f.stat().st_size > 10_000 and f.read_bytes()[:4] == b"\x89PNG"


def test_pareto_picks_the_large_fronts_and_shows_every_pair(episodes, tmp_path):
    ep = episodes["fronts3"]
    picks = fg.pick_fronts(ep, k=4)
    assert picks == [2, 4]  # the one-member fronts only when nothing larger is left
    fig = fg.pareto_figure(ep)
    labels = {ax.get_xlabel() + "/" + ax.get_ylabel() for ax in fig.get_axes()}
    assert len(labels) == 3  # J1/J2, J1/J3, J2/J3
    fg.save_figure(fig, tmp_path / "p3.png")
    fig2 = fg.pareto_figure(episodes["fronts2"])
    assert len([ax for ax in fig2.get_axes() if ax.get_visible()]) == 2
    assert fg.pareto_figure(episodes["pair"]) is None


def test_pair_windows_match_the_metric_for_two_robots(episodes):
    from robotenv import metrics

    ep = run_episode("tracker", "paper-fast", 0, steps=120, warmup=False)
    assert fg.pair_crossing_windows(ep, 0, 1) == metrics.crossing_windows(ep)
    assert metrics.crossing_windows(ep)  # the crossing at ~8 s is inside 120 steps


def test_frames_denser_where_things_move(episodes):
    ep = episodes["pair"]
    ks = fg.frame_indices(ep, max_frames=15)
    assert ks[0] == 0 and ks[-1] == 40 and len(ks) <= 17
    assert np.all(np.diff(ks) > 0)


@pytest.mark.parametrize("name", ["ring", "moving"])
def test_animation_is_written(episodes, name, tmp_path):
    from PIL import Image

    ep = episodes[name]
    p = fg.write_animation(ep, tmp_path / "a.gif", max_frames=12, title="tracker on test")
    im = Image.open(p)
    assert im.n_frames >= 10 and im.size == (512, 512)
    if name == "moving":  # a contact leaves red in the last frame (red x, red title)
        im.seek(im.n_frames - 1)
        rgb = np.asarray(im.convert("RGB")).astype(int)
        assert ((rgb[..., 0] > 200) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60)).sum() > 20


def test_write_figures_says_what_it_draws(episodes, tmp_path):
    said = []
    first = {"tracker": episodes["pair"], "mopso": episodes["fronts2"]}
    paths = fg.write_figures(tmp_path, first, say=said.append)
    assert {p.name for p in paths} == {"tracker.png", "mopso.png", "mopso_pareto.png",
                                       "comparison.png"}
    assert said == ["drawing figures: 4 figure(s)"]


def test_panel_labels_go_past_z():
    assert [fg._panel(k) for k in (0, 25, 26, 35, 701, 702)] == ["a", "z", "aa", "aj", "zz",
                                                                 "aaa"]


@pytest.mark.slow
def test_episode_figure_of_nine_robots(tmp_path):
    """Three panels per robot ran past the letter z at 9 robots: the episode figure raised
    IndexError and evaluate.py lost its whole summary (exit 1, a traceback; seen with 12)."""
    import math

    from robotenv.scenario import Lissajous

    n = 9
    leaders = tuple(Lissajous(w0=0.2, phase=2 * math.pi * i / n, ax=2.0, ay=2.0, ratio=1.0)
                    for i in range(n))
    starts = tuple((2.0 * math.cos(lead.phase), 2.0 * math.sin(lead.phase), 0.0)
                   for lead in leaders)
    sc = get_scenario("ring-4").replace(name="ring-9", leaders=leaders, starts=starts)
    ep = run_episode("tracker", sc, 0, steps=3, warmup=False)
    p = fg.save_figure(fg.episode_figure(ep), tmp_path / "ep.png")
    assert p.read_bytes()[:4] == b"\x89PNG"


def test_a_figure_that_fails_is_skipped_with_a_warning(episodes, tmp_path, monkeypatch):
    """A drawing error (like the 9-robot IndexError) used to take the whole summary with it."""
    def broken(*_a, **_k):
        raise IndexError("string index out of range")

    monkeypatch.setattr(fg, "episode_figure", broken)
    said = []
    written = fg.write_figures(tmp_path, {"tracker": episodes["pair"]}, say=said.append)
    assert [p.name for p in written] == ["comparison.png"]
    assert ("warning: the episode figure of tracker could not be drawn (IndexError: string "
            "index out of range); skipped") in said
