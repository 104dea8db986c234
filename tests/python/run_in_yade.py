"""Run pytest inside a yade session: yade -n -x tests/python/run_in_yade.py [pytest args].

Tests then see YADE's O, Vector3, Matrix3 and yade modules; tests marked with the
'yade' fixture skip themselves in plain python3."""
import sys

import pytest

code = pytest.main(sys.argv[1:])
# yade -x ignores the script's return value: leave through os._exit with pytest's code
import os

sys.stdout.flush()
sys.stderr.flush()
os._exit(int(code))
