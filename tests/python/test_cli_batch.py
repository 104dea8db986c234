"""scripts/compress.py driven by a yade-batch table, and --resume with options that differ
from the run's (integration tests, seconds each; yade-batch ones about 15 s)."""
import json
import os
import shutil
import subprocess

import pytest

from yadefiber import compress as C

from conftest import INSIDE_YADE, SOURCE_DIR

pytestmark = pytest.mark.skipif(INSIDE_YADE, reason="runs its own processes (python3 and yade): once, from /usr/bin/python3")
from test_compress import SCRIPT, TINY, readCsv, runScript

TABLE = os.path.join(SOURCE_DIR, "scripts", "compress.table")


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture
def finished(tmp_path):
    out = str(tmp_path / "run")
    p = runScript(TINY + ["--out", out, "--no-plot", "--quiet"])
    assert p.returncode == 0, p.stderr
    return out


def summary(out):
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


# ---- --resume with other options --------------------------------------------------------------
def test_resume_with_larger_rho1_extends_the_compression(finished):
    before = readCsv(os.path.join(finished, "compress.csv"))
    p = runScript(["--resume", finished, "--rho1", "0.6", "--no-plot"])
    assert p.returncode == 0, p.stderr
    assert "extended to rho1 = 0.6" in p.stdout
    rows = readCsv(os.path.join(finished, "compress.csv"))
    assert strip(rows[:len(before)]) == strip(before)
    added = [float(r["density"]) for r in rows[len(before):]]
    assert added == pytest.approx(C.densitySchedule(0.45, 0.6, 0.12), rel=1e-12)
    s = summary(finished)
    assert s["parameters"]["rho1"] == 0.6 and s["parameters"]["rho1Path"] == [0.45, 0.6] and s["finished"]
    # the extended plan is part of the run: a later resume neither repeats nor drops increments
    p = runScript(["--resume", finished, "--quiet", "--no-plot"])
    assert p.returncode == 0, p.stderr
    assert strip(readCsv(os.path.join(finished, "compress.csv"))) == strip(rows)


@pytest.mark.parametrize("args,needles", [
    (["--alpha", "7"], ["--alpha = 7", "alpha = 6"]),
    (["--rho1", "0.3"], ["--rho1 = 0.3", "rho1 = 0.45"]),
    (["--steps", "5000"], ["--steps = 5000", "steps = 4000"]),
    (["--unload"], ["--unload = True", "unload = False"]),
    (["--no-overlap"], ["--no-overlap", "overlap = True"]),
    (["--stresses", "1e-4"], ["--stresses", "stresses = None"]),
    (["--out", "/tmp/elsewhere"], ["--out", "its own directory"]),
])
def test_resume_with_contradicting_option_is_refused(finished, args, needles):
    before = open(os.path.join(finished, "compress.csv")).read()
    p = runScript(["--resume", finished, "--quiet"] + args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    line = p.stderr.strip()
    assert "\n" not in line and line.startswith("compress.py: error: ")
    for n in needles:
        assert n in line, line
    assert open(os.path.join(finished, "compress.csv")).read() == before


def test_resume_accepts_free_options_and_agreeing_ones(finished):
    before = readCsv(os.path.join(finished, "compress.csv"))
    p = runScript(["--resume", finished, "--threads", "1", "--quiet", "--no-plot", "--checkpoint-every", "5",
                   "--alpha", "6", "--rho1", "0.45", "--out", finished])
    assert p.returncode == 0, p.stderr
    assert strip(readCsv(os.path.join(finished, "compress.csv"))) == strip(before)


def test_resume_of_an_older_summary_without_newer_parameters(finished):
    s = summary(finished)
    for k in ("trace", "freeStop"):
        del s["parameters"][k]
    with open(os.path.join(finished, "summary.json"), "w") as f:
        json.dump(s, f)
    p = runScript(["--resume", finished, "--quiet", "--no-plot"])
    assert p.returncode == 0, p.stderr


def test_extension_after_unloading_began_is_refused(tmp_path):
    out = str(tmp_path / "run")
    p = runScript(TINY + ["--out", out, "--no-plot", "--quiet", "--unload"])
    assert p.returncode == 0, p.stderr
    p = runScript(["--resume", out, "--rho1", "0.6", "--quiet"])
    assert p.returncode == 2 and "unload" in p.stderr and "--rho1" in p.stderr, p.stderr


# ---- yade-batch -------------------------------------------------------------------------------
needBatch = pytest.mark.skipif(shutil.which("yade-batch") is None, reason="yade-batch is not installed")


def batch(tmp_path, table, timeout=300):
    log = str(tmp_path / "job.%.@.log")
    p = subprocess.run(["yade-batch", "--job-threads", "1", "-j", "1", "--log", log, table, SCRIPT],
                       capture_output=True, text=True, timeout=timeout, cwd=str(tmp_path))
    logs = {f: open(os.path.join(str(tmp_path), f)).read() for f in os.listdir(str(tmp_path)) if f.endswith(".log")}
    return p, logs


@needBatch
def test_yade_batch_runs_the_shipped_table(tmp_path):
    p, logs = batch(tmp_path, TABLE)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert len(logs) == 2, logs.keys()
    for seed in (1, 2):
        out = str(tmp_path / "out" / "batch" / ("a10-s%d" % seed))
        s = summary(out)
        assert s["finished"] and s["alpha"] == 10 and s["n_fibers"] == 30 and s["seed"] == seed
        assert s["parameters"]["steps"] == 5000
        rows = readCsv(os.path.join(out, "compress.csv"))
        assert [float(r["density"]) for r in rows] == pytest.approx(C.densitySchedule(0.25, 0.45, 0.17), rel=1e-12)


@needBatch
def test_yade_batch_table_with_unknown_or_bad_column_fails_with_one_line(tmp_path):
    table = str(tmp_path / "bad.table")
    with open(table, "w") as f:
        f.write("description alpah\nx 10\n")
    p, logs = batch(tmp_path, table)
    (log,) = logs.values()
    errs = [l for l in log.splitlines() if l.startswith("compress.py: error: ")]
    assert len(errs) == 1 and "alpah" in errs[0] and "Traceback" not in log, log
    with open(table, "w") as f:
        f.write("description alpha\ny 10.5\n")
    for f in os.listdir(str(tmp_path)):
        if f.endswith(".log"):
            os.unlink(os.path.join(str(tmp_path), f))
    p, logs = batch(tmp_path, table)
    (log,) = logs.values()
    errs = [l for l in log.splitlines() if l.startswith("compress.py: error: ")]
    assert len(errs) == 1 and "alpha = 10.5" in errs[0] and "integer" in errs[0], log
