"""The main job in YADE's GUI: the fibers appear in the 3D view and move every increment.

Runs `yade tests/gui/gui_run.py` (scripts/compress.py on a tiny scene with YADE's SnapshotEngine
saving the 3D view after every increment) under Xvfb, with a pseudo-terminal from `script` (YADE's
Qt event loop runs from IPython's terminal input hook, so a plain pipe would leave the windows
unpainted). Checks: one snapshot per increment, each showing more than the background (the beads
are drawn), and the view follows the compression: most consecutive snapshots differ and the last
differs from the first. (The snapshot is rendered asynchronously and sometimes shows the frame
before the increment, so not every pair differs; that bodies follow the network after every
increment is tested exactly in test_yade_interop.)
"""
import glob
import os
import shutil
import subprocess

import numpy as np
import pytest

from conftest import INSIDE_YADE, SOURCE_DIR


@pytest.mark.skipif(INSIDE_YADE, reason="starts its own yade GUI; run once, from /usr/bin/python3")
def test_main_job_shows_the_fibers_moving_in_the_3d_view(tmp_path):
    for tool in ("xvfb-run", "script", "yade"):
        assert shutil.which(tool), "%s is needed (tools/deps.sh installs it)" % tool
    out = str(tmp_path / "gui")
    env = dict(os.environ, FIBER_SOURCE_DIR=SOURCE_DIR, LIBGL_ALWAYS_SOFTWARE="1")
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 800x600x24 +extension GLX +render",
           "script", "-qfec", "yade %s %s" % (os.path.join(SOURCE_DIR, "tests", "gui", "gui_run.py"), out), "/dev/null"]
    p = subprocess.run(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                       timeout=150)
    log = p.stdout.decode(errors="replace")[-3000:]
    assert p.returncode == 0, log
    import matplotlib.image as mpimg
    shots = sorted(glob.glob(os.path.join(out, "view-*.png")))
    rows = open(os.path.join(out, "job", "compress.csv")).read().strip().splitlines()[1:]
    assert len(rows) >= 5 and len(shots) >= len(rows), (len(rows), shots, log)
    images = [mpimg.imread(s)[..., :3] for s in shots[:len(rows)]]
    for s, im in zip(shots, images):
        background = np.median(im.reshape(-1, 3), axis=0)
        drawn = np.abs(im - background).sum(axis=2) > 0.1
        assert drawn.mean() > 0.05, "%s shows almost nothing but background (%.3f)" % (s, drawn.mean())
    def changed(a, b):
        return np.abs(a - b).sum(axis=2).astype(bool).mean() > 0.01
    moves = [changed(a, b) for a, b in zip(images, images[1:])]
    assert sum(moves) >= len(moves) / 2, moves
    assert changed(images[0], images[-1])
