"""What every test shares: a design cache of the run's own, never the user's.

Servers started by the tests (in process or as subprocesses, which inherit the
environment) keep their controller designs under XDG_CACHE_HOME. One directory per test
run keeps the user's ~/.cache untouched, and lets every server after the first one of
the run start from a warm cache. Tests of the cache itself pass a directory explicitly.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

_CACHE_HOME: list[str] = []


def pytest_configure(config: pytest.Config) -> None:
    path = tempfile.mkdtemp(prefix="biartic-test-cache-")
    _CACHE_HOME.append(path)
    os.environ["XDG_CACHE_HOME"] = path


def pytest_unconfigure(config: pytest.Config) -> None:
    for path in _CACHE_HOME:
        shutil.rmtree(path, ignore_errors=True)
