"""Run after `cmake --install build` (tools/test.sh does): yadefiber imports in a yade session
and in /usr/bin/python3 with no PYTHONPATH, from the installed location, and works."""
import os
import sys

import yadefiber

where = os.path.dirname(yadefiber.__file__)
ok = "dist-packages" in where and "/build" not in where
net = yadefiber.FiberNetwork.random(nFibers=5, alpha=4, density=0.05, seed=1)
ok = ok and net.numNodes == 20 and abs(net.density - 0.05) < 1e-12
print("yadefiber", yadefiber.__version__, "from", where, "OK" if ok else "WRONG")
sys.stdout.flush()
os._exit(0 if ok else 1)
