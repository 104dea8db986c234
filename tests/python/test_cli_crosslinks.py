"""scripts/compress.py --crosslink-at: the contacts bonded once, at the first loading increment at
or beyond the density, recorded in the CSV and the summary, kept through --resume (seconds)."""
import json
import os

import pytest

from test_compress import readCsv, runScript
from conftest import INSIDE_YADE

pytestmark = pytest.mark.skipif(INSIDE_YADE, reason="runs its own processes: once, from /usr/bin/python3")

# alpha rho from 3.5 to 6: through the transition (alpha rho_c about 4.6), contacts to bond at 0.45
RUN = ["--alpha", "10", "--fibers", "30", "--rho0", "0.35", "--increment", "0.12", "--steps", "4000", "--seed", "3",
       "--threads", "1"]
XL = ["--crosslink-at", "0.45", "--KX", "2.0", "--no-plot"]


def test_crosslink_at_a_density_then_compress_and_unload(tmp_path):
    out = str(tmp_path / "run")
    p = runScript(RUN + ["--rho1", "0.6"] + XL + ["--unload", "--out", out])
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("cross-linked") == 1
    rows = readCsv(os.path.join(out, "compress.csv"))
    s = json.load(open(os.path.join(out, "summary.json")))
    x = s["crosslinks"]
    assert s["parameters"]["crosslinkAt"] == 0.45 and s["parameters"]["KX"] == 2.0
    assert x["bonds"] > 0 and x["density"] >= 0.45 and x["KX"] == 2.0 and x["fraction"] == 1.0
    k = x["increment"]
    # the increment that was bonded is the first loading one at or beyond 0.45
    assert float(rows[k - 1]["density"]) == x["density"]
    assert all(float(r["density"]) < 0.45 for r in rows[:k - 1])
    counts = [int(r["crosslinks"]) for r in rows]
    assert counts[:k] == [0] * k and set(counts[k:]) == {x["bonds"]}
    # further compression strains the bonds
    assert max(float(r["e_crosslink"]) for r in rows[k:]) > 0
    assert all(float(r["e_crosslink"]) == 0 for r in rows[:k])


def test_crosslinks_survive_resume(tmp_path):
    out = str(tmp_path / "run")
    # stops right after the bonded increment: the bonds are in the final checkpoint
    p = runScript(RUN + ["--rho1", "0.46"] + XL + ["--out", out])
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("cross-linked") == 1
    first = json.load(open(os.path.join(out, "summary.json")))["crosslinks"]
    assert first["bonds"] > 0
    p = runScript(["--resume", out, "--rho1", "0.6"])
    assert p.returncode == 0, p.stderr
    assert "cross-linked" not in p.stdout  # made once: the resumed network has them
    rows = readCsv(os.path.join(out, "compress.csv"))
    after = json.load(open(os.path.join(out, "summary.json")))["crosslinks"]
    assert after == first
    k = first["increment"]
    assert set(int(r["crosslinks"]) for r in rows[k:]) == {first["bonds"]} and len(rows) > k


@pytest.mark.parametrize("args, flag", [(["--crosslink-at", "1.2"], "crosslink-at"),
                                        (["--crosslink-at", "0.45", "--crosslink-fraction", "0"], "crosslink-fraction"),
                                        (["--crosslink-at", "0.45", "--KX", "-1"], "KX")])
def test_bad_crosslink_options_are_refused(tmp_path, args, flag):
    p = runScript(RUN + ["--rho1", "0.6"] + args + ["--out", str(tmp_path / "run")])
    assert p.returncode == 2 and ("--" + flag) in p.stderr, p.stderr
    assert not os.path.exists(str(tmp_path / "run"))
