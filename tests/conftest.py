"""Suite-wide set-up: nothing the tests launch sends rerun usage analytics.

Every process the tests start (CLIs in subprocesses included) inherits an
``XDG_CONFIG_HOME`` in which ``rerun analytics disable`` has been run
(:func:`star_twin.recording.replay.viewer_env`), in a temporary folder of the session.
"""
from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _rerun_analytics_off(tmp_path_factory):
    from star_twin.recording.replay import viewer_env

    saved = {k: os.environ.get(k) for k in ("STAR_TWIN_RERUN_CONFIG", "XDG_CONFIG_HOME")}
    os.environ["STAR_TWIN_RERUN_CONFIG"] = str(tmp_path_factory.mktemp("rerun-config"))
    os.environ["XDG_CONFIG_HOME"] = viewer_env()["XDG_CONFIG_HOME"]
    import rerun_bindings

    assert not rerun_bindings.analytics_allowed()
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
