"""Ctrl-C and progress in long C++ runs (issue 29 item 4): SIGINT stops QuenchedVerletIntegrator
and FireIntegrator runs within about a second with KeyboardInterrupt, at a completed step from
which a later run continues bit for bit; a progress callback is called at a bounded rate; none of
it changes the trajectory. The SIGINT tests send the signal to a separate process (python3 and
`yade -n -x`). Runs in /usr/bin/python3 and inside yade (tests/python/run_in_yade.py)."""
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import yadefiber as yf
from conftest import INSIDE_YADE

pytestmark = pytest.mark.skipif(INSIDE_YADE, reason="runs its own processes (python3 and yade): once, from /usr/bin/python3")


def network(nFibers=60):
    return yf.FiberNetwork.random(nFibers, 20, 0.3, seed=7)


def make(kind):
    return yf.QuenchedVerletIntegrator() if kind == "QV" else yf.FireIntegrator(tolerance=1e-14)


def digest(net):
    return hashlib.sha256(np.asarray(net.pos).tobytes() + np.asarray(net.vel).tobytes()).hexdigest()


class Stop(Exception):
    pass


@pytest.mark.parametrize("kind", ["QV", "FIRE"])
def test_progress_is_called_at_a_bounded_rate_and_changes_no_bit(kind, threads):
    """progressEvery=0: a report at every chunk (each forcing a completed step in quenched
    Verlet's fused steps); the trajectory is that of a run without a callback. 2200 nodes: split
    runs on two threads."""
    a, b = network(110), network(110)
    calls = []
    t0 = time.monotonic()
    ra = make(kind).run(a, 1500, progress=lambda s, r: calls.append((s, r, time.monotonic() - t0)), progressEvery=0)
    rb = make(kind).run(b, 1500)
    assert digest(a) == digest(b) and ra.steps == rb.steps == 1500 and ra.residual == rb.residual
    assert calls and all(0 <= s <= 1500 and np.isfinite(r) for s, r, _ in calls)
    assert [s for s, _, _ in calls] == sorted(s for s, _, _ in calls)
    # a rate bound: one call per chunk at most; chunks double from one step up to about 0.1 s
    assert len(calls) <= 2 + np.log2(1500) + 20 * ra.wallTime
    assert len({s for s, _, _ in calls}) == len(calls)
    # progressEvery = 1 s on a run of a fraction of a second: at most the first check
    few = []
    make(kind).run(network(), 300, progress=lambda s, r: few.append(s), progressEvery=1.0)
    assert len(few) <= 1


@pytest.mark.parametrize("kind", ["QV", "FIRE"])
def test_an_exception_in_progress_stops_at_a_completed_step_that_continues_bit_for_bit(kind, threads):
    a, b = network(110), network(110)
    ia = make(kind)
    seen = []

    def progress(steps, residual):
        seen.append(steps)
        if len(seen) == 3:
            raise Stop()

    with pytest.raises(Stop):
        ia.run(a, 10 ** 6, progress=progress, progressEvery=0)
    k = seen[-1]
    assert 0 < k < 10 ** 6
    ia.run(a, 2000 - k)
    make(kind).run(b, 2000)
    assert digest(a) == digest(b)


@pytest.mark.parametrize("kind", ["QV", "FIRE"])
def test_sigint_in_process_stops_at_a_completed_step(kind):
    """The signal handler's KeyboardInterrupt comes out of run(); the network is at some step k
    of the uninterrupted trajectory (found by stepping a reference one step per run() call), and
    both continue alike."""
    net, ref = network(30), network(30)
    integ, iref = make(kind), make(kind)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            integ.run(net, 10 ** 8)
    finally:
        timer.cancel()
    assert time.monotonic() - t0 < 3
    target = digest(net)
    for k in range(1, 200000):
        iref.run(ref, 1)
        if digest(ref) == target:
            break
    else:
        pytest.fail("the interrupted state is not a step of the trajectory")
    integ.run(net, 100)
    iref.run(ref, 100)
    assert digest(net) == digest(ref)


def test_run_arguments_are_named():
    net = network(10)
    with pytest.raises(TypeError, match="invalid progress of Python type int: must be None or a callable"):
        yf.FireIntegrator().run(net, 10, progress=3)
    with pytest.raises(ValueError, match="progressEvery"):
        yf.FireIntegrator().run(net, 10, progress=print, progressEvery=-1)
    with pytest.raises(TypeError, match=r"QuenchedVerletIntegrator.run\(\) got an unexpected keyword argument 'steps'"):
        yf.QuenchedVerletIntegrator().run(net, steps=10)
    with pytest.raises(TypeError, match="invalid net of Python type str"):
        yf.QuenchedVerletIntegrator().run("net", 10)
    assert yf.QuenchedVerletIntegrator().run(net=net, maxSteps=5).steps == 5


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    import yadefiber as yf
    kind, threads = sys.argv[-2], int(sys.argv[-1])
    yf.setNumThreads(threads)
    net = yf.FiberNetwork.random(200, 20, 0.3, seed=7)
    integ = yf.QuenchedVerletIntegrator() if kind == "QV" else yf.FireIntegrator(tolerance=1e-14)
    print("ready", flush=True)
    try:
        integ.run(net, 3000000)
        print("finished", flush=True)
    except KeyboardInterrupt:
        stopped = time.monotonic()
        ok = bool(np.all(np.isfinite(np.asarray(net.pos))) and np.all(np.isfinite(np.asarray(net.vel))))
        r = integ.run(net, 10)
        print("interrupted", ok, r.steps, bool(np.isfinite(r.residual)), flush=True)
        print("stopped at", repr(stopped), flush=True)
    sys.exit(0)
""")


def default_sigint():
    # a shell starts background jobs with SIGINT ignored, and Python then installs no handler:
    # the child gets the default disposition, as a program started from a terminal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("interpreter,kind,threads_", [
    ("python3", "QV", 1), ("python3", "QV", 2), ("python3", "FIRE", 1), ("python3", "FIRE", 2),
    ("yade", "QV", 2), ("yade", "FIRE", 1)])
def test_sigint_stops_a_long_run_in_another_process(tmp_path, interpreter, kind, threads_):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    if interpreter == "yade":
        yade = shutil.which("yade")
        if not yade:
            pytest.skip("no yade")
        cmd = [yade, "-n", "-x", str(script), kind, str(threads_)]
    else:
        cmd = ["/usr/bin/python3", str(script), kind, str(threads_)]
    env = dict(os.environ)
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=default_sigint)
    try:
        line = ""
        deadline = time.monotonic() + 120
        while "ready" not in line and time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line and p.poll() is not None:
                break
        assert "ready" in line, p.stderr.read()
        time.sleep(1.0)  # well into run()
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
        latency = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert "interrupted True 10 True" in out, (out, err)
    # the guarantee is about run(): it returns within about 0.1 s plus one step of the signal
    # (CLOCK_MONOTONIC is one clock for both processes); the margin is for a loaded machine.
    # Leaving the interpreter afterwards (yade's shutdown) is bounded more loosely.
    stopped = float(re.search(r"stopped at (\S+)", out).group(1))
    assert 0 <= stopped - t0 < 2.0, stopped - t0
    assert latency < 20, latency


SCENE_CHILD = textwrap.dedent("""
    import json, sys, time
    import yadefiber
    from yadefiber import engines
    net = yadefiber.FiberNetwork.random(nFibers=10, alpha=8, density=0.05, seed=4)
    O.engines = [engines.FiberPeriIsoCompressor(net, goal=0.5, increment=0.02, relax="quench", tolerance=1e-6,
                                                maxSteps=600, label="fiberComp"),
                 PyRunner(command="import time; time.sleep(0.4); lastSlowIter = O.iter", iterPeriod=1)]
    print("ready", flush=True)
    try:
        O.run(1000, True)
        print("finished", flush=True)
    except KeyboardInterrupt:
        stopped = time.monotonic()
        O.save(sys.argv[-1])
        print(json.dumps({"stopped": stopped, "iter": O.iter, "subStep": O.subStep, "running": O.running,
                          "lastSlowIter": lastSlowIter, "rows": len(fiberComp.rows)}), flush=True)
""")


def test_sigint_stops_yades_run_at_an_iterations_end(tmp_path):
    """Ctrl-C during O.run(n, True) with a fiber engine in the scene (YADE's own wait sees it only when
    the run ends): the loop pauses at the end of the current iteration, KeyboardInterrupt comes once
    the thread is out of it (every engine of that iteration ran), the scene saves, and the process
    ends normally instead of aborting under a thread still in a PyRunner."""
    yade = shutil.which("yade")
    if not yade:
        pytest.skip("no yade")
    script = tmp_path / "scene.py"
    script.write_text(SCENE_CHILD)
    p = subprocess.Popen([yade, "-n", "-x", str(script), str(tmp_path / "s.yade.gz")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"),
                         preexec_fn=default_sigint)
    try:
        line, deadline = "", time.monotonic() + 120
        while "ready" not in line and time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line and p.poll() is not None:
                break
        assert "ready" in line, p.stderr.read()
        time.sleep(1.5)  # a few iterations into O.run
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, (p.returncode, out[-2000:], err[-2000:])
    assert "Ctrl-C: the simulation stops at the end of its current iteration" in err
    r = json.loads(out.strip().splitlines()[-1])
    assert r["subStep"] == -1 and r["running"] is False and r["lastSlowIter"] == r["iter"] - 1
    assert 2 <= r["iter"] < 100 and r["rows"] == r["iter"]
    assert 0 <= r["stopped"] - t0 < 5.0  # within one iteration (0.4 s and an increment) of the signal
    assert (tmp_path / "s.yade.gz").stat().st_size > 1000


def test_a_script_that_ends_with_the_loop_running_exits_normally(tmp_path):
    """yade -x with O.run(n) and no wait: at the interpreter's exit the loop is paused and its iteration
    let end (Python finalized under the simulation thread in a PyRunner aborts the process)."""
    yade = shutil.which("yade")
    if not yade:
        pytest.skip("no yade")
    script = tmp_path / "ends.py"
    script.write_text(SCENE_CHILD.split("print(\"ready\"")[0] + "O.run(1000)\nprint('script ends', flush=True)\n")
    r = subprocess.run([yade, "-n", "-x", str(script), str(tmp_path / "unused.yade.gz")], capture_output=True,
                       text=True, timeout=120, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert r.returncode == 0 and "script ends" in r.stdout, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "the script ended with the simulation running" in r.stderr
