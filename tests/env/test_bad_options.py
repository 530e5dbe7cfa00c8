"""Reset options that are not a dict: a ValueError naming what is expected (before: ``"x"``
gave ``dict()``'s message about 'update sequence element #0', ``3`` a TypeError, and a
list of pairs was taken as options)."""

import pytest

import robotenv


@pytest.mark.parametrize("options", ["x", 3, [("start_noise", 0.1)], 0.5, True])
@pytest.mark.parametrize("make", [
    lambda: robotenv.parallel_env(scenario="paper-fast"),
    lambda: robotenv.vector_env(2, scenario="paper-fast"),
])
def test_options_must_be_a_dict(make, options):
    env = make()
    with pytest.raises(ValueError, match=r"reset options must be None or a dict \{name: value\} "
                       r"of \('start_noise', .*got "):
        env.reset(seed=0, options=options)


def test_autoreset_options_must_be_a_dict():
    venv = robotenv.vector_env(2, scenario="paper-fast")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"reset options must be None or a dict"):
        venv.set_autoreset_options("start_noise=0.1")


def test_start_noise_too_large_for_crowded_starts_is_named():
    """16 robots 0.165 m apart: no draw of start_noise 0.2 m is free of contact (before: a bare
    RuntimeError that named neither the option nor the reason)."""
    from robotenv.scenario import Lissajous, Scenario

    leaders = tuple(Lissajous(w0=0.1, cx=(i % 4) * 0.165, cy=(i // 4) * 0.165, ax=0.5, ay=0.5)
                    for i in range(16))
    starts = tuple(((i % 4) * 0.165 + 0.5, (i // 4) * 0.165, 1.57) for i in range(16))
    sc = Scenario(name="grid", leaders=leaders, starts=starts, max_steps=5)
    match = (r"reset option start_noise = 0.2 m: could not draw start poses free of contact in "
             r"1000 tries for the 16 robots of scenario 'grid' \(closest starts 0.165 m apart, "
             r"bodies need 0.160 m\); lower start_noise")
    for env in (robotenv.parallel_env(scenario=sc), robotenv.vector_env(2, scenario=sc)):
        with pytest.raises(ValueError, match=match):
            env.reset(seed=0, options={"start_noise": 0.2})
        env.reset(seed=0, options={"start_noise": 0.001})  # a small one still draws
