"""scripts/compress.py and its checkpoints under interruption: SIGKILL during stress control,
an interrupt inside a stress increment, two writers into one output directory, stale locks, a
full disk (seconds each)."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import yadefiber
from yadefiber import compress as C

from test_compress import SCRIPT, TINY, readCsv, runScript
from conftest import INSIDE_YADE

pytestmark = pytest.mark.skipif(INSIDE_YADE, reason="runs its own processes (python3 and yade): once, from /usr/bin/python3")

# A run whose stress phase lasts about a second (16 stress-controlled increments after 7 loading
# ones), long enough to be killed inside it.
STRESS = ["--alpha", "8", "--fibers", "60", "--rho0", "0.2", "--rho1", "0.4", "--increment", "0.12", "--seed", "3",
          "--threads", "1", "--steps", "20000", "--tol", "1e-6", "--stresses", "1e-4,1e-3,2e-4", "--no-plot", "--quiet"]


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def phases(path):
    try:
        return [r["phase"] for r in readCsv(path)]
    except (OSError, KeyError):
        return []


def startAndWait(args, out, until, timeout=60):
    """Start the script; return it once until(rows' phases) holds (polling the CSV), or None if
    it ended first."""
    proc = subprocess.Popen([sys.executable, SCRIPT] + args + ["--out", out], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + timeout
    csv = os.path.join(out, "compress.csv")
    while time.time() < deadline:
        if until(phases(csv)):
            return proc
        if proc.poll() is not None:
            return None
        time.sleep(0.005)
    proc.kill()
    raise AssertionError("the run never reached the awaited state")


@pytest.fixture(scope="module")
def stressReference(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("ref") / "run")
    p = runScript(STRESS + ["--out", out])
    assert p.returncode == 0, p.stderr
    rows = readCsv(os.path.join(out, "compress.csv"))
    assert sum(r["phase"] == "stress" for r in rows) >= 8, "the reference run has too short a stress phase"
    return rows


@pytest.mark.parametrize("stressRowsBeforeKill", [1, 5])
def test_kill_during_stress_control_then_resume_gives_the_uninterrupted_csv(tmp_path, stressReference,
                                                                           stressRowsBeforeKill):
    full = stressReference
    out = str(tmp_path / "killed")
    proc = startAndWait(STRESS, out, lambda ph: ph.count("stress") >= stressRowsBeforeKill)
    assert proc is not None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = readCsv(os.path.join(out, "compress.csv"))
    nStress = sum(r["phase"] == "stress" for r in partial)
    assert stressRowsBeforeKill <= nStress < sum(r["phase"] == "stress" for r in full), "not killed in the stress phase"
    p = runScript(["--resume", out, "--quiet", "--no-plot"])
    assert p.returncode == 0, p.stderr
    resumed = readCsv(os.path.join(out, "compress.csv"))
    assert strip(resumed) == strip(full)
    with open(os.path.join(out, "summary.json")) as f:
        assert json.load(f)["finished"] is True


class Interrupt(Exception):
    pass


def test_interrupt_inside_a_stress_increment_resumes_exactly(tmp_path, monkeypatch):
    """Quenched Verlet with traces checkpoints inside increments; interrupted right after the
    k-th checkpoint (inside the load increment, inside stress increments before and after the
    bracket of the first and of the second target is set), the compressor rebuilt
    from the checkpoint continues with the rows and traces of the uninterrupted run, bit for bit."""
    def make(net, path):
        return C.FiberIsoCompressor(net, relax="quench", tolerance=0.0, maxSteps=3000, trace=True,
                                    checkpoint=path, checkpointEvery=0.0)
    args = dict(stresses=[2e-4, 6e-5], increment=0.05, stressTolerance=0.1)
    net = yadefiber.FiberNetwork.random(nFibers=30, alpha=8, density=0.5, seed=6)
    ref = make(net, str(tmp_path / "ref.npz"))
    ref.step(0.6)
    list(ref.compressToStress(**args))
    nStress = sum(r["phase"] == "stress" for r in ref.rows)
    assert nStress >= 4
    original = C.saveCheckpoint
    for k in (4, 60, 200, 330):
        calls = {"n": 0, "partialStress": False, "bracket": False}

        def save(path, net_, comp=None, extra=None):
            original(path, net_, comp, extra)
            calls["n"] += 1
            if calls["n"] == k:
                calls["partialStress"] = comp.partial is not None and comp.partial["phase"] == "stress"
                sc = comp.stressControl
                calls["bracket"] = bool(sc and sc["lo"] and sc["hi"])
                raise Interrupt()
        monkeypatch.setattr(C, "saveCheckpoint", save)
        path = str(tmp_path / ("c%d.npz" % k))
        net = yadefiber.FiberNetwork.random(nFibers=30, alpha=8, density=0.5, seed=6)
        comp = make(net, path)
        with pytest.raises(Interrupt):
            comp.step(0.6)
            list(comp.compressToStress(**args))
        monkeypatch.setattr(C, "saveCheckpoint", original)
        back, state = C.loadCheckpoint(path)
        again = make(back, path)
        again.rows, again.traces, again.partial = state["rows"], state["traces"], state["partial"]
        again.stressControl = state["stressControl"]
        if not state["rows"]:
            again.step(0.6)
        list(again.compressToStress(**args))
        assert strip(again.rows) == strip(ref.rows), k
        assert again.traces == ref.traces, k
        if k >= 200:  # inside stress increments with the bracket set, of the first and second target
            assert calls["partialStress"] and calls["bracket"], k


def test_old_checkpoint_without_stress_state_still_loads(tmp_path):
    """A checkpoint of format yadefiber-checkpoint-1 written before stressControl existed."""
    net = yadefiber.FiberNetwork.random(nFibers=10, alpha=5, density=0.2, seed=1)
    path = str(tmp_path / "old.npz")
    st = yadefiber.state.networkState(net)
    state = {"format": C.CHECKPOINT_FORMAT, "version": "0.1.0", "params": st["params"], "settings": st["settings"],
             "rows": [], "traces": [], "partial": None, "wallTotal": 1.5, "extra": {}}
    np.savez(path, **{k: st[k] for k in C.NETWORK_ARRAYS},
             state=np.frombuffer(json.dumps(state).encode(), dtype=np.uint8))
    back, s = C.loadCheckpoint(path)
    assert s["stressControl"] is None and s["wallTotal"] == 1.5
    assert np.array_equal(np.array(back.pos), np.array(net.pos))


# ---- the lock ---------------------------------------------------------------------------------
def test_second_writer_into_a_running_directory_is_refused(tmp_path):
    out = str(tmp_path / "run")
    first = startAndWait(STRESS, out, lambda ph: len(ph) >= 1)
    assert first is not None
    try:
        assert os.path.exists(os.path.join(out, C.DirectoryLock.fileName))
        for args in (STRESS + ["--out", out], ["--resume", out, "--quiet", "--no-plot"]):
            p = runScript(args)
            assert p.returncode == 2, (p.returncode, p.stderr)
            lines = p.stderr.strip().splitlines()
            assert len(lines) == 1 and "in use by another run" in lines[0] and str(first.pid) in lines[0], p.stderr
    finally:
        _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert not os.path.exists(os.path.join(out, C.DirectoryLock.fileName))  # released at the end
    # the first run's result is whole: the refused writers changed nothing
    rows = readCsv(os.path.join(out, "compress.csv"))
    assert [int(r["increment"]) for r in rows] == list(range(1, len(rows) + 1))
    with open(os.path.join(out, "summary.json")) as f:
        assert json.load(f)["finished"] is True


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / C.DirectoryLock.fileName).write_text("%d\n" % dead.pid)
    p = runScript(TINY + ["--out", str(out), "--no-plot"])
    assert p.returncode == 0, p.stderr
    assert "took over the lock" in p.stdout and str(dead.pid) in p.stdout
    assert not (out / C.DirectoryLock.fileName).exists()


def test_lock_in_process():
    """The lock excludes a second holder in another process and is free again after release."""
    import tempfile
    d = tempfile.mkdtemp()
    try:
        probe = ("import sys; from yadefiber import compress as C\n"
                 "try:\n    C.DirectoryLock(sys.argv[1]).acquire()\nexcept C.DirectoryLocked as e:\n"
                 "    print('locked', e); sys.exit(3)\n")
        with C.DirectoryLock(d) as lock:
            assert open(lock.path).read().strip() == str(os.getpid())
            p = subprocess.run([sys.executable, "-c", probe, d], capture_output=True, text=True)
            assert p.returncode == 3 and str(os.getpid()) in p.stdout, p.stdout + p.stderr
        p = subprocess.run([sys.executable, "-c", probe, d], capture_output=True, text=True)
        assert p.returncode == 0, p.stdout + p.stderr
    finally:
        shutil.rmtree(d)


# ---- full disk --------------------------------------------------------------------------------
def test_atomic_write_on_a_full_disk_leaves_the_old_file_and_no_temporary(tmp_path):
    path = str(tmp_path / "f.csv")
    C.writeAtomically(path, lambda f: f.write("old\n"))

    def full(f):
        f.write(b"partial" if "b" in f.mode else "partial")
        raise OSError(28, "No space left on device")
    with pytest.raises(OSError) as info:
        C.writeAtomically(path, full)
    assert info.value.filename == path and info.value.errno == 28
    assert open(path).read() == "old\n"
    assert os.listdir(str(tmp_path)) == ["f.csv"]
    net = yadefiber.FiberNetwork.random(nFibers=10, alpha=5, density=0.2, seed=1)
    ck = str(tmp_path / "c.npz")
    real = os.fsync
    try:
        os.fsync = lambda fd: (_ for _ in ()).throw(OSError(28, "No space left on device"))
        with pytest.raises(OSError) as info:
            C.saveCheckpoint(ck, net)
    finally:
        os.fsync = real
    assert info.value.filename == ck
    assert sorted(os.listdir(str(tmp_path))) == ["f.csv"]


def mountTmpfs(where, size):
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    os.makedirs(where)
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=%s" % size, "tmpfs", where], capture_output=True)
    if p.returncode != 0:
        pytest.skip("cannot mount a tmpfs here: %s" % p.stderr.decode().strip())


def test_full_disk_ends_with_one_line_and_resume_then_completes(tmp_path, stressReference):
    mnt = str(tmp_path / "mnt")
    mountTmpfs(mnt, "4m")
    try:
        out = os.path.join(mnt, "run")
        proc = startAndWait(STRESS, out, lambda ph: len(ph) >= 3)
        assert proc is not None, "the run ended before the disk could be filled"
        filler = os.path.join(mnt, "filler")
        with open(filler, "wb") as f:  # take every free byte
            try:
                while True:
                    f.write(b"\0" * 65536)
                    f.flush()
            except OSError:
                pass
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("compress.py: error: cannot write " + out), err
        assert "No space left on device" in lines[0] and "Traceback" not in err
        left = sorted(os.listdir(out))
        assert not [n for n in left if ".tmp" in n], left
        assert C.DirectoryLock.fileName not in left
        # a stale temporary of an older version (killed while the disk was full) is cleaned up
        open(os.path.join(out, "checkpoint.npz.tmp.999999"), "wb").close()
        os.unlink(filler)
        p = runScript(["--resume", out, "--no-plot"])
        assert p.returncode == 0, p.stderr
        assert "removed %s" % os.path.join(out, "checkpoint.npz.tmp.999999") in p.stdout
        assert not [n for n in os.listdir(out) if ".tmp" in n]
        assert strip(readCsv(os.path.join(out, "compress.csv"))) == strip(stressReference)
    finally:
        subprocess.run(["umount", mnt])
