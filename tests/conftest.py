"""Fixtures of the whole suite."""

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _sb3_fallback_log_dir(tmp_path_factory):
    """SB3's fallback logger folder inside pytest's temporary tree, not ``/tmp/SB3-<date>``.

    ``learn()`` on a model without ``set_logger`` calls ``configure(None, [""])``, which makes an
    empty ``/tmp/SB3-<date>`` folder per call unless ``$SB3_LOGDIR`` names one. The tests give
    their models an in-memory logger (``Logger(folder=None, output_formats=[])``); this catches
    any that does not, so the suite leaves nothing behind in ``/tmp`` (pytest prunes its own).
    """
    previous = os.environ.get("SB3_LOGDIR")
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3-fallback-logs"))
    yield
    if previous is None:
        os.environ.pop("SB3_LOGDIR", None)
    else:
        os.environ["SB3_LOGDIR"] = previous
