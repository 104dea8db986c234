"""The compression protocol on LAMMPS over MPI (yadefiber.lammps_compress), against ours.

Every run is a subprocess under ``mpirun --allow-run-as-root --oversubscribe -np P`` with a
timeout, on the alpha = 10, N_F = 60 network. Skipped without LAMMPS's Python module
(python3-lammps, liblammps-dev), mpi4py or mpirun.

What is compared with ours (scripts/compress.py --relax fire at the same tolerance): the
relaxed observables of every increment, not trajectories (LAMMPS's FIRE 2.0 and ours take
different steps). Both start from the same relaxed entangled state (a checkpoint of ours at
rho = 0.5, relaxed to 1e-7), so that the compression follows one branch of minima; from a
random start the first relaxations of the two codes land in different minima (z 9.03 against
9.27 after the first increment of the overlapping start at rho = 0.45, measured), which says
nothing about either code. Tolerances, with the measured differences in brackets:

- contacts per fiber: at most one contact, 2/N_F (0 or 1 contact). z counts node pairs closer
  than 0.996 D; two states relaxed to max|F| D/K_B <= 1e-6 differ by up to ~1e-6 D, so a pair
  within that of 0.996 D may count in one and not the other.
- E/N_F: 1e-4 relative (9e-8). A state relaxed to residual r is within ~N r^2 / k_soft of
  its minimum, 600 x 1e-12 / 1e-4 ~ 6e-6 K_B with the softest modes of an entangled network,
  ~1e-4 of E; the tables add 1e-8 (docs/LAMMPS.md).
- pressure: 1e-3 relative (7e-6; 1.5e-4 over ten 1 % increments): the virial is linear in
  the residual forces times distances, less averaged than the energy.
"""
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import yadefiber
from yadefiber import compress as C

from conftest import INSIDE_YADE, SOURCE_DIR

PYTHON = "/usr/bin/python3"
MPIRUN = shutil.which("mpirun")
SCRIPT = os.path.join(SOURCE_DIR, "scripts", "compress.py")
PROG = "yadefiber.lammps_compress"


def _haveLammps():
    r = subprocess.run([PYTHON, "-c", "import lammps, mpi4py; lammps.lammps(cmdargs=['-log', 'none', "
                                      "'-screen', 'none']).close()"], capture_output=True, timeout=60)
    return r.returncode == 0


pytestmark = [pytest.mark.skipif(INSIDE_YADE, reason="runs its own MPI processes: once, from /usr/bin/python3"),
              pytest.mark.skipif(MPIRUN is None or not _haveLammps(),
                                reason="needs mpirun, mpi4py and LAMMPS's Python module (python3-lammps)")]

# the comparison run: 3 increments of 3 % from the relaxed state at rho = 0.5
RUN = ["--rho1", "0.5463635", "--increment", "0.03", "--tol", "1e-6", "--steps", "20000"]
Z_TOL_CONTACTS = 1
E_REL_TOL = 1e-4
P_REL_TOL = 1e-3


def env():
    e = dict(os.environ, OMP_NUM_THREADS="1")
    return e


def mpirun(np_, args, timeout=240, module=True):
    cmd = [MPIRUN, "--allow-run-as-root", "--oversubscribe", "-np", str(np_), PYTHON]
    cmd += (["-m", PROG] if module else []) + list(args)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env())


def readCsv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def relaxedStart(path):
    """Our checkpoint of the alpha = 10, N_F = 60 network, overlapping random start at rho = 0.5,
    relaxed by our FIRE to 1e-7 (an entangled state, z ~ 10)."""
    net = yadefiber.FiberNetwork.random(nFibers=60, alpha=10, density=0.5, seed=3)
    comp = C.FiberIsoCompressor(net, relax="fire", tolerance=1e-7, maxSteps=50000)
    comp.step(0.5)
    assert comp.rows[-1]["converged"] and comp.rows[-1]["contacts_per_fiber"] > 5
    C.saveCheckpoint(path, net)
    return net


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Ours (scripts/compress.py --resume on a directory holding the start) and the driver at
    np 1 and 2 (--from-checkpoint the same start), the same schedule and tolerance."""
    d = tmp_path_factory.mktemp("lmpc")
    start = str(d / "start.npz")
    relaxedStart(start)
    ours = d / "ours"
    ours.mkdir()
    shutil.copy(start, ours / "checkpoint.npz")
    params = dict(alpha=10, fibers=60, seed=3, rho0=0.5, rho1=float(RUN[1]), increment=0.03, unload=False,
                  stresses=None, relax="fire", tol=1e-6, steps=20000, KS=1.0, KB=1.0, KI=1.0, effectiveDiameter=0.996,
                  stabilityTol=0.02, retain=0.9, overlap=True, trace=False, freeStop=None)
    with open(ours / "summary.json", "w") as f:
        json.dump({"parameters": params}, f)
    p = subprocess.run([PYTHON, SCRIPT, "--resume", str(ours), "--no-plot", "--quiet", "--threads", "1"],
                       capture_output=True, text=True, timeout=120, env=env())
    assert p.returncode == 0, p.stderr
    out = {"start": start, "ours": str(ours)}
    for n in (1, 2):
        o = str(d / ("lmp%d" % n))
        p = mpirun(n, ["--from-checkpoint", start, "--out", o, "--quiet"] + RUN)
        assert p.returncode == 0, p.stdout + p.stderr
        out[n] = o
    return out


@pytest.mark.parametrize("ranks", [1, 2])
def test_same_relaxed_observables_as_ours(runs, ranks):
    ours = readCsv(os.path.join(runs["ours"], "compress.csv"))
    lmp = readCsv(os.path.join(runs[ranks], "compress.csv"))
    assert len(ours) == len(lmp) == 3
    for a, b in zip(ours, lmp):
        assert math.isclose(float(a["density"]), float(b["density"]), rel_tol=1e-12)
        assert b["converged"] == "1" and float(b["residual"]) <= 1e-6
        dz = abs(float(a["contacts_per_fiber"]) - float(b["contacts_per_fiber"]))
        assert dz <= Z_TOL_CONTACTS * 2.0 / 60 + 1e-12, (a["increment"], a["contacts_per_fiber"], b["contacts_per_fiber"])
        for k, tol in (("energy_per_fiber", E_REL_TOL), ("e_stretch", 10 * E_REL_TOL), ("e_bend", 10 * E_REL_TOL),
                       ("e_contact", E_REL_TOL), ("pressure", P_REL_TOL)):
            assert math.isclose(float(a[k]), float(b[k]), rel_tol=tol), (a["increment"], k, a[k], b[k])


def test_one_and_two_ranks_agree(runs):
    a = readCsv(os.path.join(runs[1], "compress.csv"))
    b = readCsv(os.path.join(runs[2], "compress.csv"))
    for r, s in zip(a, b):
        assert abs(float(r["contacts_per_fiber"]) - float(s["contacts_per_fiber"])) <= 2.0 / 60 + 1e-12
        assert math.isclose(float(r["energy_per_fiber"]), float(s["energy_per_fiber"]), rel_tol=E_REL_TOL)


def test_energy_split_and_contacts_are_ours_on_the_gathered_state(runs):
    """The last row's LAMMPS energy split and pressure are our model's on the positions the
    driver wrote (to the tables' error), and its contact columns are our rule's."""
    net, state = C.loadCheckpoint(os.path.join(runs[2], "checkpoint.npz"))
    row = state["rows"][-1]
    e, nf = net.energy(), net.numFibers
    for k, col in (("stretch", "e_stretch"), ("bend", "e_bend"), ("contact", "e_contact"), ("total", "energy_per_fiber")):
        assert math.isclose(row[col], e[k] / nf, rel_tol=1e-6), (k, row[col], e[k] / nf)
    assert math.isclose(row["pressure"], net.pressure(), rel_tol=1e-6)
    obs = C.observe(net)
    assert row["contacts_per_fiber"] == obs["contacts_per_fiber"]
    assert row["max_stretch_strain"] == obs["max_stretch_strain"]
    for k, v in C.contactDefinitions(net).items():
        assert row[k] == v
    assert abs(row["residual"] - yadefiber.FireIntegrator(tolerance=1.0).run(net, 0).residual) < 1e-7


def test_outputs_read_like_scripts_compress(runs):
    """Same CSV header; summary with scripts/compress.py's keys; validation/report.py reads it."""
    with open(os.path.join(runs["ours"], "compress.csv")) as f, open(os.path.join(runs[2], "compress.csv")) as g:
        assert f.readline() == g.readline()
    with open(os.path.join(runs[2], "summary.json")) as f:
        s = json.load(f)
    with open(os.path.join(runs["ours"], "summary.json")) as f:
        o = json.load(f)
    assert set(o) - {"software"} <= set(s)
    assert set(o["parameters"]) <= set(s["parameters"])
    assert s["finished"] and s["increments"] == 3 and s["lammps"]["ranks"] == 2
    rows = [r for r in C.loadCheckpoint(os.path.join(runs[2], "checkpoint.npz"))[1]["rows"]]
    assert s["transition"] == json.loads(json.dumps(C.detectTransition(rows)))
    sys.path.insert(0, os.path.join(SOURCE_DIR, "validation"))
    try:
        import report
    finally:
        sys.path.pop(0)
    parsed = report.readCsv(os.path.join(runs[2], "compress.csv"))
    assert [r["contacts_per_fiber"] for r in parsed] == [r["contacts_per_fiber"] for r in rows]
    assert all(r["contacts_change"] is None for r in parsed)


def test_checkpoint_round_trip_is_exact(runs, tmp_path):
    """ours -> LAMMPS (2 ranks) -> ours without a step: positions and velocities bitwise, for a
    network whose positions LAMMPS's (x, image) cannot all hold exactly; and a LAMMPS-written
    checkpoint back through LAMMPS the same way."""
    net = yadefiber.FiberNetwork.random(nFibers=60, alpha=10, density=0.3, seed=11)
    yadefiber.FireIntegrator(tolerance=1e-3).run(net, 400)   # velocities left non-zero
    pos = np.array(net.pos)
    a, b = net.fiberOffsets[0], net.fiberOffsets[1]
    pos[a:b, 0] += -1e-17 - pos[a, 0]                         # fiber 0's first node at x = -1e-17
    net.pos = pos
    L = np.diag(np.array(net.hSize))
    k = np.floor(pos / L)
    assert np.any((pos - k * L) + k * L != pos), "the test needs positions fl(x + n L) cannot represent"
    assert np.any(np.array(net.vel) != 0)
    src = str(tmp_path / "ours.npz")
    C.saveCheckpoint(src, net)
    for ck in (src, os.path.join(runs[2], "checkpoint.npz")):
        o = str(tmp_path / ("rt_%d" % len(os.listdir(tmp_path))))
        p = mpirun(2, ["--from-checkpoint", ck, "--stop-after", "0", "--rho1", "0.9", "--out", o, "--quiet"])
        assert p.returncode == 0, p.stderr
        a, sa = C.loadCheckpoint(ck)
        b, sb = C.loadCheckpoint(os.path.join(o, "checkpoint.npz"))
        assert np.array_equal(np.array(a.pos), np.array(b.pos))
        assert np.array_equal(np.array(a.vel), np.array(b.vel))
        assert np.array_equal(np.array(a.hSize), np.array(b.hSize))
        assert np.array_equal(a.fiberOffsets, b.fiberOffsets)
        assert [getattr(a, k) for k in ("D", "KS", "KB", "KI", "mass", "skin")] == \
            [getattr(b, k) for k in ("D", "KS", "KB", "KI", "mass", "skin")]
        assert sb["rows"] == sa["rows"]


AFFINE = textwrap.dedent('''
    import json, sys
    import numpy as np
    from mpi4py import MPI
    import yadefiber
    from yadefiber._lammps_mpi import LammpsFibers
    comm = MPI.COMM_WORLD
    net = None
    if comm.rank == 0:
        net = yadefiber.FiberNetwork.random(nFibers=60, alpha=10, density=0.3, seed=5)
        yadefiber.FireIntegrator(tolerance=1e-3).run(net, 300)
    s = LammpsFibers(comm, net, sys.argv[1])
    s.loadExact(net.pos if comm.rank == 0 else None)
    out = []
    for f in ([0.97, 0.97, 0.97], [0.95, 1.02, 0.9]):
        g = s.gather()
        own, img = s.owners(), s.images()
        F = np.diag(f)
        box0 = s.box()
        s.affineStep(F, F @ box0)
        g1 = s.gather()
        own1 = s.owners()
        if comm.rank == 0:
            out.append({"u0": g[0].tolist(), "u1": g1[0].tolist(), "v1": g1[1].tolist(), "own": own.tolist(),
                        "own1": own1.tolist(), "img": img.tolist(), "F": F.tolist(), "box0": box0.tolist(),
                        "box": s.box().tolist()})
    s.close()
    if comm.rank == 0:
        json.dump(out, open(sys.argv[2], "w"))
''')


def test_affine_step_moves_centres_onto_the_map_on_two_ranks(tmp_path):
    script = tmp_path / "affine.py"
    script.write_text(AFFINE)
    res = tmp_path / "affine.json"
    p = mpirun(2, [str(script), str(tmp_path / "w"), str(res)], module=False)
    assert p.returncode == 0, p.stdout + p.stderr
    net = yadefiber.FiberNetwork.random(nFibers=60, alpha=10, density=0.3, seed=5)
    offs = np.asarray(net.fiberOffsets)
    for step in json.load(open(res)):
        u0, u1, F = np.array(step["u0"]), np.array(step["u1"]), np.array(step["F"])
        own, img = np.array(step["own"]), np.array(step["img"])
        # the case that matters: fibers on both ranks, fibers across the periodic boundary
        split = [f for f in range(60) if len(set(own[offs[f]:offs[f + 1]])) > 1]
        across = [f for f in range(60) if len({tuple(r) for r in img[offs[f]:offs[f + 1]]}) > 1]
        assert len(split) >= 3 and len(across) >= 3 and set(split) & set(across)
        assert set(np.array(step["own1"])) == {0, 1}
        tol = 64 * np.finfo(float).eps * np.max(np.abs(u0))
        for f in range(60):
            a, b = offs[f], offs[f + 1]
            c0, c1 = u0[a:b].mean(axis=0), u1[a:b].mean(axis=0)
            assert np.max(np.abs(c1 - F @ c0)) <= tol, (f, c1 - F @ c0)
            d = u1[a:b] - u0[a:b]        # rigid: every node of the fiber moved by the same vector
            assert np.max(np.abs(d - d[0])) <= tol, f
        assert np.all(np.array(step["v1"]) == 0)
        # ours on the same positions
        net.pos = u0
        net.hSize = step["box0"]
        net.deformCell(np.array(step["box"]), "fibers")
        assert np.max(np.abs(np.array(net.pos) - u1)) <= tol


# ---- bad input: one line on rank 0, status 2 on every rank, no hang ------------------------
def _oneError(p, words):
    lines = [l for l in p.stderr.splitlines() if l.startswith(PROG + ": error:")]
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr and "Traceback" not in p.stdout
    for w in words:
        assert w in lines[0], lines[0]


def test_unknown_option(tmp_path):
    _oneError(mpirun(2, ["--bogus", "1", "--out", str(tmp_path)], timeout=60), ["--bogus"])


def test_bad_value(tmp_path):
    _oneError(mpirun(2, ["--tol", "0", "--out", str(tmp_path)], timeout=60), ["--tol", "0"])


def test_checkpoint_of_another_format(tmp_path):
    bad = tmp_path / "other.npz"
    state = json.dumps({"format": "somebody-else-7"}).encode()
    np.savez(bad, pos=np.zeros((2, 3)), vel=np.zeros((2, 3)), fiberOffsets=[0, 2], hSize=np.eye(3),
             state=np.frombuffer(state, dtype=np.uint8))
    _oneError(mpirun(2, ["--from-checkpoint", str(bad), "--out", str(tmp_path / "o")], timeout=60),
              ["--from-checkpoint", "somebody-else-7"])
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a checkpoint at all")
    _oneError(mpirun(2, ["--from-checkpoint", str(junk), "--out", str(tmp_path / "o")], timeout=60),
              ["--from-checkpoint", "corrupted"])


def test_checkpoint_of_another_model(tmp_path):
    ck = str(tmp_path / "ck.npz")
    C.saveCheckpoint(ck, yadefiber.FiberNetwork.random(nFibers=6, alpha=10, density=0.1, seed=1, KB=1.0))
    _oneError(mpirun(2, ["--from-checkpoint", ck, "--KB", "2", "--out", str(tmp_path / "o")], timeout=60),
              ["--KB", "another model"])
    _oneError(mpirun(2, ["--from-checkpoint", ck, "--alpha", "20", "--out", str(tmp_path / "o")], timeout=60),
              ["--alpha", "another model"])


def test_a_cross_linked_checkpoint_is_refused(tmp_path):
    ck = str(tmp_path / "ck.npz")
    net = yadefiber.FiberNetwork.random(nFibers=20, alpha=10, density=0.4, seed=1)
    yadefiber.FireIntegrator(tolerance=1e-4).run(net, 20000)
    assert net.crossLink() > 0
    C.saveCheckpoint(ck, net)
    _oneError(mpirun(2, ["--from-checkpoint", ck, "--out", str(tmp_path / "o")], timeout=60),
              ["--from-checkpoint", "cross-links"])


def test_more_ranks_than_the_network_splits_over(tmp_path):
    # 4 fibers of 10 nodes: a cell 4.2 D wide at rho = 0.4, two sub-domains of 2.1 D < 2.5 D
    _oneError(mpirun(2, ["--fibers", "4", "--alpha", "10", "--rho0", "0.1", "--rho1", "0.4", "--out",
                         str(tmp_path / "o")], timeout=60), ["2 MPI ranks", "at most 1 rank"])
