"""O.save, then O.load in a new yade session, then yadefiber.engines.restore(): the fiber engines continue
bit for bit. Each case runs two separate `yade -n -x` processes: A runs, saves mid-run and continues; B
loads A's file, restores and continues; the positions, velocities, records and YADE's clock must be equal
to the last bit. Runs from plain python3 (skipped inside yade, where it would only nest the same)."""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from conftest import INSIDE_YADE

YADE = shutil.which("yade")
pytestmark = [pytest.mark.skipif(YADE is None, reason="yade not installed"),
              pytest.mark.skipif(INSIDE_YADE, reason="starts its own yade processes")]

SETUP = {
    "relaxer-quench": """
net = yadefiber.FiberNetwork.random(15, 8, 0.3, seed=5)
O.engines = O.engines + [engines.FiberRelaxer(net, yadefiber.QuenchedVerletIntegrator(tolerance=0.0),
                                              stepsPerIteration=40, plotEvery=1, label='fiberEngine')]
""",
    "relaxer-fire": """
net = yadefiber.FiberNetwork.random(15, 8, 0.3, seed=5)
O.engines = O.engines + [engines.FiberRelaxer(net, yadefiber.FireIntegrator(tolerance=1e-12),
                                              stepsPerIteration=40, label='fiberEngine')]
""",
    "compressor-fire": """
net = yadefiber.FiberNetwork.random(12, 8, 0.08, seed=6)
O.engines = O.engines + [engines.FiberPeriIsoCompressor(net, goal=0.14, increment=0.08, relax='fire',
                                                        tolerance=1e-6, maxSteps=1500, label='fiberEngine')]
""",
    "compressor-quench-stress": """
net = yadefiber.FiberNetwork.random(12, 8, 0.25, seed=7)
O.engines = O.engines + [engines.FiberPeriIsoCompressor(net, stresses=[-4e-6], increment=0.2, relax='quench',
                                                        tolerance=1e-7, maxSteps=800, label='fiberEngine')]
""",
}

SCRIPT = r"""
import json, os, sys
import numpy as np
import yadefiber
from yade import plot
from yadefiber import engines
mode, outdir = sys.argv[1:3]
setups = json.loads(os.environ["FIBER_SETUP"])
first, second = 3, 3


def dump(case):
    e = fiberEngine
    net = e.net
    rows = e.rows if hasattr(e, "compressor") else []
    np.savez(os.path.join(outdir, "%s-%s.npz" % (case, mode)), pos=np.array(net.pos), vel=np.array(net.vel),
             hSize=np.array([[net.hSize[i, j] for j in range(3)] for i in range(3)]))
    return {"iter": O.iter, "time": O.time, "dt": O.dt, "fiberSteps": e.fiberSteps, "iterations": e.iterations,
            "rows": [{k: v for k, v in r.items() if k != "wall_s"} for r in rows],
            "bodies": [list(O.bodies[i].state.pos) for i in range(len(O.bodies))],
            "plotIter": list(plot.data.get("iter", []))}


out = {}
for case in sorted(setups):
    scene = os.path.join(outdir, case + ".yade.gz")
    O.reset()
    plot.reset()
    if mode == "A":
        exec(setups[case])
        O.run(first, True)
        O.save(scene)
        O.run(second, True)
    else:
        O.load(scene)
        try:  # without restore: the message must say what to call
            O.run(1, True)
            out[case + "-norestore"] = "ran"
        except Exception as exc:
            out[case + "-norestore"] = str(exc)
        O.load(scene)
        engines.restore()
        O.run(second, True)
    out[case] = dump(case)
json.dump(out, open(os.path.join(outdir, mode + ".json"), "w"))
sys.stdout.flush()
os._exit(0)
"""


def runYade(outdir, mode):
    script = outdir / "run.py"
    script.write_text(SCRIPT)
    env = dict(os.environ, FIBER_SETUP=json.dumps(SETUP), OMP_NUM_THREADS="1")
    import yadefiber  # the yade processes import the same build as this test
    env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(os.path.dirname(os.path.abspath(yadefiber.__file__)))] +
                                        [os.path.abspath(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    r = subprocess.run([YADE, "-n", "-x", str(script), mode, str(outdir)], env=env, cwd=str(outdir),
                       capture_output=True, text=True, timeout=300)
    res = outdir / (mode + ".json")
    assert r.returncode == 0 and res.exists(), "yade %s failed:\n%s\n%s" % (mode, r.stdout[-3000:], r.stderr[-3000:])
    return json.loads(res.read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Process A runs every case 3 + 3 iterations, saving after 3; process B loads and runs 3."""
    d = tmp_path_factory.mktemp("saveload")
    return d, runYade(d, "A"), runYade(d, "B")


@pytest.mark.parametrize("case", sorted(SETUP))
def test_save_load_restore_continues_bit_for_bit(runs, case):
    d, A, B = runs
    a, b = A[case], B[case]
    za, zb = np.load(str(d / (case + "-A.npz"))), np.load(str(d / (case + "-B.npz")))
    for k in ("pos", "vel", "hSize"):
        assert za[k].tobytes() == zb[k].tobytes(), k
    assert a["iter"] == b["iter"] == 6
    assert a["time"] == b["time"] and a["dt"] == b["dt"] and a["time"] > 0
    assert a["fiberSteps"] == b["fiberSteps"] and a["iterations"] == b["iterations"] == 6
    assert a["rows"] == b["rows"]
    assert a["bodies"] == b["bodies"] and len(a["bodies"]) == len(za["pos"])  # the saved bodies, refreshed
    if case.startswith("compressor"):
        assert len(a["rows"]) == 6
    if case == "relaxer-quench":
        assert np.abs(za["vel"]).max() > 0  # the velocities were in flight at the save
    if case == "compressor-quench-stress":
        # the save fell inside the secant search of the target, between a bracketing state before it
        # and one after: the steps after the save are not the plain steps of relative size `increment`
        assert [r["phase"] for r in a["rows"]] == ["stress"] * 6
        ratios = [a["rows"][k]["density"] / a["rows"][k - 1]["density"] for k in range(3, 6)]
        assert all(abs(q - 1.2) > 1e-3 and abs(q - 1 / 1.2) > 1e-3 for q in ratios), ratios


@pytest.mark.parametrize("case", sorted(SETUP))
def test_load_without_restore_says_what_to_call(runs, case):
    d, A, B = runs
    assert "yadefiber.engines.restore()" in B[case + "-norestore"]
