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
