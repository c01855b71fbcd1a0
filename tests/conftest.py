"""Test-wide settings: a private spectrum cache for every test, and fdrender.testing's pytest plugin.

No test reads or writes the user's spectrum cache; the plugin (--fdrender-regenerate) is loaded whether or
not fdrender is installed with its entry point."""

import pytest

pytest_plugins = ["fdrender.testing"]


@pytest.fixture(autouse=True)
def private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FDRENDER_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
