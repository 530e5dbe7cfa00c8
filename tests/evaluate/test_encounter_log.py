"""scripts/encounter_log.py: the logged state belongs to the recorded episode."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import encounter_log as el  # noqa: E402

from robotenv.metrics import tracking_errors  # noqa: E402


def test_one_record_per_step_matching_the_episode():
    log, ep = el.encounter_log("pso", "paper-fast", 0, steps=15)
    assert len(log) == 15
    # without observation noise the controller sees the true poses the episode records
    errs = np.stack([r.errors for r in log])
    np.testing.assert_allclose(errs, tracking_errors(ep)[:15], atol=1e-9)
    assert np.allclose([r.time for r in log], ep.times[:15])
    r = log[0]
    assert r.ranks.shape == (2,) and r.sides.shape == (2, 2) and r.room.shape == (2, 2)
    line = el.describe(r)
    assert line.startswith("t=") and "rank=" in line and "room=[]" in line


def test_refuses_a_controller_that_is_not_an_nmpc():
    with pytest.raises(ValueError, match=r"NMPC controller .*'tracker'"):
        el.encounter_log("tracker", "paper-fast", 0, steps=3)


def test_bad_command_line_values():
    with pytest.raises(SystemExit):
        el.main(["--agent", "pso", "--scenario", "paper-fast", "--every", "0"])
