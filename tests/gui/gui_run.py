"""Run scripts/compress.py in YADE's GUI (3D view open) on a tiny scene and save a snapshot of the
3D view after every increment, then quit. Used by tests/python/test_gui.py under Xvfb:

    xvfb-run -a -s "-screen 0 800x600x24" script -qfc "yade tests/gui/gui_run.py OUTDIR" /dev/null

The main job itself adds nothing for this: its PyRunner does one increment per YADE iteration; this
wrapper appends YADE's own SnapshotEngine (one PNG per iteration) and a PyRunner that exits once
the job has written its summary (finished), with a watchdog in case the GUI never draws.
"""
import json
import os
import sys
import threading

out = sys.argv[1]
os.makedirs(out, exist_ok=True)
threading.Timer(90.0, lambda: os._exit(3)).start()  # watchdog: never hang the test suite
script = os.path.join(os.environ["FIBER_SOURCE_DIR"], "scripts", "compress.py")
sys.argv = [script, "--alpha", "8", "--fibers", "40", "--rho0", "0.25", "--rho1", "0.5", "--increment", "0.12",
            "--out", os.path.join(out, "job"), "--no-plot", "--quiet"]
exec(compile(open(script).read(), script, "exec"))

from yade import O, PyRunner, qt  # noqa: E402


def quitWhenDone():
    try:
        with open(os.path.join(out, "job", "summary.json")) as f:
            done = json.load(f).get("finished")
    except (OSError, ValueError):
        done = False
    if done:
        os._exit(0)


O.engines = O.engines + [qt.SnapshotEngine(fileBase=os.path.join(out, "view-"), iterPeriod=1),
                         PyRunner(command="quitWhenDone()", iterPeriod=1)]
