"""Shared fixtures: run either in /usr/bin/python3 or inside yade (tests/python/run_in_yade.py)."""
import builtins
import os
import sys

import pytest

INSIDE_YADE = "yade" in sys.modules and hasattr(builtins, "O") or "yade.system" in sys.modules
SOURCE_DIR = os.environ.get("FIBER_SOURCE_DIR", os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))


@pytest.fixture
def yade():
    """The yade module with O, Vector3, Matrix3; skips the test outside a yade session."""
    if not INSIDE_YADE:
        pytest.skip("needs a yade session (run through tests/python/run_in_yade.py)")
    import yade as y
    return y


@pytest.fixture
def source_dir():
    return SOURCE_DIR


@pytest.fixture
def O(yade):
    """YADE's Omega with an empty scene (no bodies, no engines), reset again afterwards."""
    o = builtins.O
    o.reset()
    yield o
    o.reset()


@pytest.fixture(params=[1, 2], ids=["1thread", "2threads"])
def threads(request):
    """Each test twice, with one and with two OpenMP threads (the previous count restored)."""
    import yadefiber as yf
    old = yf.numThreads()
    yf.setNumThreads(request.param)
    yield request.param
    yf.setNumThreads(old)
