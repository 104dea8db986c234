"""Bad input to scripts/compress.py and to the compressor's API: every case is refused with one
line naming the option (or the path and the reason), exit status 2, no traceback, and nothing
written; the library names the parameter (seconds each)."""
import os
import stat
import subprocess

import numpy as np
import pytest

import yadefiber
from yadefiber import compress as C

from test_compress import TINY, readCsv, runScript
from conftest import INSIDE_YADE

pytestmark = pytest.mark.skipif(INSIDE_YADE, reason="runs its own processes (python3 and yade): once, from /usr/bin/python3")

LONG = "x" * 300

BAD = [
    # (args, what the one line must contain)
    (["--resume", ""], ["--resume", "''", "directory of a run"]),
    (["--resume", "/nonexistent/run"], ["--resume", "/nonexistent/run", "no such directory"]),
    (["--out", ""], ["--out", "''", "directory path"]),
    (["--increment", "1e-9"], ["--increment", "1e-09", "limit of 100000"]),
    (["--rho0", "1e-300"], ["--rho0", "1e-300", "cell edge"]),
    (["--steps", "18446744073709551616"], ["--steps", "18446744073709551616"]),
    (["--seed", "18446744073709551616"], ["--seed", "18446744073709551616"]),
    (["--KS", "1e308"], ["numerical instability", "non-finite residual", "KS = 1e+308"]),
    (["--stresses", "1e-300"], ["stress control", "1e-300"]),
    (["--stresses", "1e9"], ["stress control", "1e+09", "cannot be bracketed", "0.99"]),
    (["--relax", "quench", "--quench-rule", "edge"], ["--quench-rule", "'edge'", "'node' or 'component'"]),
    (["--quench-rule", "component"], ["--quench-rule", "'component'", "needs --relax quench"]),
]


def oneLine(p):
    assert p.returncode == 2, (p.returncode, p.stdout[-800:], p.stderr[-800:])
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("compress.py: error: "), p.stderr
    return lines[0]


@pytest.mark.parametrize("args,needles", BAD, ids=[" ".join(a) or "empty" for a, _ in BAD])
def test_bad_value_is_one_line_exit_2(tmp_path, args, needles):
    out = str(tmp_path / "o")
    line = oneLine(runScript(TINY + ["--out", out, "--quiet", "--no-plot"] + args, timeout=120))
    for n in needles:
        assert n in line, line
    refusedUpFront = not any(n in line for n in ("instability", "stress control"))
    if refusedUpFront:
        assert not os.path.exists(out), "a refused command wrote %s" % os.listdir(out)


def test_unstable_model_leaves_no_stable_row(tmp_path):
    out = str(tmp_path / "o")
    oneLine(runScript(TINY + ["--out", out, "--quiet", "--no-plot", "--KS", "1e308"]))
    assert readCsv(os.path.join(out, "compress.csv")) == []  # the header only
    import json
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    assert s["finished"] is False and "InstabilityError" in s["stopped"]
    assert all(v is None for v in s["packing_density"].values())


def test_unreachable_stress_target_ends_bounded_and_left_never_negative(tmp_path):
    out = str(tmp_path / "o")
    p = runScript(TINY + ["--out", out, "--no-plot", "--stresses", "1e-300"], timeout=120)
    oneLine(p)
    rows = readCsv(os.path.join(out, "compress.csv"))
    assert len(rows) <= 8 + 200
    lefts = [l.split()[-1] for l in p.stdout.splitlines() if l.strip() and l.split()[0].isdigit()]
    assert lefts and all(v == "?" or float(v.rstrip("s")) >= 0 for v in lefts), lefts
    stressLefts = [l.split()[-1] for l in p.stdout.splitlines() if " stress " in l]
    assert stressLefts and set(stressLefts) == {"?"}


@pytest.mark.parametrize("case", ["file", "long", "readonly", "unwritable-parent"])
def test_unusable_output_path_is_one_line_naming_it(tmp_path, case):
    if case == "file":
        out = tmp_path / "afile"
        out.write_text("x")
        reason = "not a directory"
    elif case == "long":
        out = tmp_path / LONG
        reason = "File name too long"
    elif case == "readonly":
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
        out = ro
        reason = "ermission denied"
        if os.geteuid() == 0:  # root writes anyway: use a read-only bind mount
            p = subprocess.run(["mount", "--bind", "-o", "ro", str(ro), str(ro)], capture_output=True)
            if p.returncode != 0:
                pytest.skip("root ignores permissions and no read-only bind mount is possible")
            subprocess.run(["mount", "-o", "remount,ro,bind", str(ro)], capture_output=True)
            reason = "Read-only file system"
    else:
        out = "/proc/no/such/dir"
        reason = "No such file or directory"
    try:
        line = oneLine(runScript(TINY + ["--out", str(out), "--quiet", "--no-plot"]))
    finally:
        if case == "readonly" and os.geteuid() == 0:
            subprocess.run(["umount", str(out)], capture_output=True)
    assert str(out)[:200] in line and reason in line, line


def test_help_shows_defaults_of_values_not_of_flags():
    p = runScript(["--help"])
    assert p.returncode == 0
    assert "(default: True)" not in p.stdout and "(default: False)" not in p.stdout
    assert "(default: %g)" % C.TOLERANCE in p.stdout  # --tol, from the library
    assert "(default: %g)" % C.STABILITY_TOLERANCE in p.stdout


# ---- the library ------------------------------------------------------------------------------
def net():
    return yadefiber.FiberNetwork.random(nFibers=10, alpha=5, density=0.3, seed=1)


API_BAD = [
    ("stabilityTolerance str", lambda n: C.FiberIsoCompressor(n, stabilityTolerance="a"), TypeError,
     ["stabilityTolerance", "'a'"]),
    ("stabilityTolerance 1", lambda n: C.FiberIsoCompressor(n, stabilityTolerance=1.0), ValueError,
     ["stabilityTolerance", "1.0"]),
    ("tolerance str", lambda n: C.FiberIsoCompressor(n, tolerance="x"), TypeError, ["tolerance"]),
    ("tolerance nan", lambda n: C.FiberIsoCompressor(n, tolerance=float("nan")), ValueError, ["tolerance", "nan"]),
    ("maxSteps huge", lambda n: C.FiberIsoCompressor(n, maxSteps=2 ** 64), ValueError, ["maxSteps", str(2 ** 64)]),
    ("maxSteps float", lambda n: C.FiberIsoCompressor(n, maxSteps=10.5), ValueError, ["maxSteps", "10.5"]),
    ("retainFraction str", lambda n: C.FiberIsoCompressor(n, retainFraction="1"), TypeError, ["retainFraction"]),
    ("effectiveDiameter 2", lambda n: C.FiberIsoCompressor(n, effectiveDiameter=2.0), ValueError,
     ["effectiveDiameter", "2.0"]),
    ("checkpointEvery str", lambda n: C.FiberIsoCompressor(n, checkpointEvery="1"), TypeError, ["checkpointEvery"]),
    ("increment 0", lambda n: list(C.FiberIsoCompressor(n).compressToStress([1e-4], increment=0)), ValueError,
     ["increment", "0"]),
    ("stressTolerance 0", lambda n: list(C.FiberIsoCompressor(n).compressToStress([1e-4], stressTolerance=0)),
     ValueError, ["stressTolerance"]),
    ("maxIncrements 0", lambda n: list(C.FiberIsoCompressor(n).compressToStress([1e-4], maxIncrements=0)),
     ValueError, ["maxIncrements", "0"]),
    ("stresses negative", lambda n: list(C.FiberIsoCompressor(n).compressToStress([-1.0])), ValueError,
     ["stresses", "-1.0"]),
    ("stresses str", lambda n: list(C.FiberIsoCompressor(n).compressToStress("1e-4")), TypeError, ["stresses"]),
    ("rhoMin above rhoMax", lambda n: list(C.FiberIsoCompressor(n).compressToStress([1e-4], rhoMin=0.995)),
     ValueError, ["rhoMin", "0.995"]),
    ("targetDensity str", lambda n: C.FiberIsoCompressor(n).step("0.5"), TypeError, ["targetDensity"]),
    ("schedule too long", lambda n: C.densitySchedule(0.1, 0.5, 1e-9), ValueError, ["increment", "1e-09", "100000"]),
    ("schedule rho0 str", lambda n: C.densitySchedule("0.1", 0.5, 0.1), TypeError, ["rho0"]),
]


@pytest.mark.parametrize("action,exc,needles", [r[1:] for r in API_BAD], ids=[r[0] for r in API_BAD])
def test_compressor_api_refuses_bad_values(action, exc, needles):
    n = net()
    with pytest.raises(exc) as info:
        action(n)
    for s in needles:
        assert s in str(info.value), str(info.value)


def test_numpy_numbers_are_accepted_like_python_ones():
    assert C.densitySchedule(np.float32(0.25), np.float64(0.5), np.float32(0.25)) == C.densitySchedule(
        float(np.float32(0.25)), 0.5, float(np.float32(0.25)))
    comp = C.FiberIsoCompressor(net(), tolerance=np.float32(1e-5), maxSteps=np.int64(2000),
                                stabilityTolerance=np.float32(0.02), retainFraction=np.float32(0.9),
                                effectiveDiameter=np.float32(0.996))
    assert isinstance(comp.tolerance, float) and comp.maxSteps == 2000
    row = comp.step(np.float32(0.33))
    assert row["density"] == pytest.approx(float(np.float32(0.33)), rel=1e-12)


def test_stress_control_outside_the_density_bounds_is_refused_in_bounded_work():
    n = net()
    comp = C.FiberIsoCompressor(n, maxSteps=3000)
    with pytest.raises(C.StressControlError, match="cannot be bracketed"):
        list(comp.compressToStress([1e9], increment=0.3))
    assert len(comp.rows) < 20 and n.density == pytest.approx(C.STRESS_RHO_MAX, rel=1e-9)


@pytest.mark.skipif(not __import__("shutil").which("yade"), reason="yade is not installed")
@pytest.mark.parametrize("args,needle", [(["--resume", ""], "--resume"), (["--KS", "1e308"], "numerical instability"),
                                         (["--increment", "1e-9"], "--increment")])
def test_errors_inside_yade_are_one_line_exit_2(tmp_path, args, needle):
    p = runScript(TINY + ["--out", str(tmp_path / "o"), "--quiet", "--no-plot"] + args, yade=True, timeout=180)
    assert p.returncode == 2, (p.returncode, p.stdout[-800:], p.stderr[-800:])
    errs = [l for l in p.stderr.splitlines() if l.startswith("compress.py: error: ")]
    assert len(errs) == 1 and needle in errs[0] and "Traceback" not in p.stderr, p.stderr
