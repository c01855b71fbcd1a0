"""Test-wide settings: no test reads or writes the user's spectrum cache; fdrender.testing's plugin
(--fdrender-regenerate) is loaded whether or not fdrender is installed with its entry point."""

import pytest

pytest_plugins = ["fdrender.testing"]


@pytest.fixture(autouse=True)
def private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FDRENDER_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
