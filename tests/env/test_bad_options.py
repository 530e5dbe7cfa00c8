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
