"""Shared test set-up: a private cache directory so tests never touch ~/.cache."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    import os

    path = tmp_path_factory.mktemp("soapy_pwfs_cache")
    old = os.environ.get("SOAPY_PWFS_CACHE")
    os.environ["SOAPY_PWFS_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("SOAPY_PWFS_CACHE", None)
    else:
        os.environ["SOAPY_PWFS_CACHE"] = old
