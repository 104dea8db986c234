"""LAMMPS export: the exported model, run by Debian's `lmp` with `run 0`, gives our energies and
forces (an independent code: LAMMPS's bond/angle harmonic, pair_style python/table, its own
neighbour list, special-bond exclusion and periodic images).

Tolerances: 1e-8 relative for the exact styles (measured ~1e-15); the tabulated styles at their
measured interpolation error (docs/LAMMPS.md). Skipped when `lmp` is not installed."""
import math
import os
import shutil
import subprocess

import numpy as np
import pytest

import yadefiber
import yadefiber.lammps as ylmp

LMP = shutil.which("lmp")
pytestmark = pytest.mark.skipif(LMP is None, reason="LAMMPS executable `lmp` not found (Debian package lammps)")


def runLammps(directory):
    """Run in.fiber in `directory`; return (energies dict, (N, 3) forces)."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(directory), OMP_NUM_THREADS="1")
    r = subprocess.run([LMP, "-in", "in.fiber", "-log", "log.lammps"], cwd=directory, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, "lmp failed:\n" + r.stdout[-3000:] + r.stderr[-3000:]
    d = ylmp.readDump(os.path.join(directory, "fiber.forces"))
    return ylmp.readEnergies(r.stdout), np.c_[d["fx"], d["fy"], d["fz"]]


def bendDeviations(pos, offs):
    """|pi - theta| of every triple, computed independently of the core (atan2 form)."""
    out = []
    for f in range(len(offs) - 1):
        for i in range(offs[f] + 1, offs[f + 1] - 1):
            a, b = pos[i - 1] - pos[i], pos[i + 1] - pos[i]
            out.append(math.pi - math.atan2(np.linalg.norm(np.cross(a, b)), a @ b))
    return np.array(out)


def compressedNetwork(hSize=None, seed=7):
    """A dense random network, every node displaced by up to 0.08 D (stretched bonds, bent
    triples, inter-fiber contacts), and fiber 0 kinked to 50 degrees at its node 3 with bonds
    shortened to 0.85 D so that the 1-3 pair (2, 4) is at 2 (0.85) sin 25 deg = 0.72 D < D: a
    same-fiber 1-3 contact. Every triple is kept at least 5e-3 rad from straight because LAMMPS's
    angle harmonic force is wrong within ~1e-3 rad of straight (clamp of sin(theta)); that case
    has its own test below."""
    base = yadefiber.FiberNetwork.random(8, 8, 0.6, seed=seed)
    rng = np.random.default_rng(seed)
    pos = np.array(base.pos)
    offs = np.array(base.fiberOffsets)
    u = pos[1] - pos[0]
    u /= np.linalg.norm(u)
    w = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
    w /= np.linalg.norm(w)
    v = math.cos(math.radians(130)) * u + math.sin(math.radians(130)) * w   # turn by 130 deg
    for k in range(4):
        pos[k] = pos[0] + 0.85 * k * u
    for k in range(4, offs[1]):
        pos[k] = pos[3] + 0.85 * (k - 3) * v
    for _ in range(100):
        trial = pos + rng.uniform(-0.08, 0.08, pos.shape)
        if bendDeviations(trial, offs).min() > 5e-3:
            pos = trial
            break
    else:
        raise RuntimeError("could not draw a configuration with every triple 5e-3 rad from straight")
    if hSize is None:
        return yadefiber.FiberNetwork(pos, offs, cellSize=base.cellSize)
    return yadefiber.FiberNetwork(pos, offs, hSize=hSize)


def checkConfiguration(net):
    """The configuration really has what the test claims: stretch, bend, inter-fiber contacts and
    a 1-3 contact; returns the contact energy."""
    e = net.energy()
    assert e["stretch"] > 1e-3 and e["bend"] > 1e-2 and e["contact"] > 1e-2
    pos = np.asarray(net.pos)
    assert np.linalg.norm(pos[4] - pos[2]) < 0.8 * net.D
    return e


def relError(F, Fref):
    return np.abs(F - Fref).max() / np.abs(Fref).max()


@pytest.mark.parametrize("shape", ["orthorhombic", "triclinic"])
def test_exact_styles_match(tmp_path, shape):
    """pair_style python + bond/angle harmonic: energy per term and forces to 1e-8 relative."""
    hSize = None
    if shape == "triclinic":
        L = yadefiber.FiberNetwork.random(8, 8, 0.6, seed=7).cellSize[0]
        # tilts beyond L/2 exercise the tilt reduction of the export
        hSize = np.array([[L, 0.7 * L, 0.2 * L], [0.0, 1.05 * L, -0.3 * L], [0.0, 0.0, 0.95 * L]])
    net = compressedNetwork(hSize)
    e = checkConfiguration(net)
    ylmp.export(net, str(tmp_path), pairStyle="python", angleStyle="harmonic")
    E, F = runLammps(str(tmp_path))
    for ours, theirs in (("stretch", "ebond"), ("bend", "eangle"), ("contact", "evdwl"), ("total", "pe")):
        assert E[theirs] == pytest.approx(e[ours], rel=1e-8), (ours, E, e)
    assert relError(F, net.forces()) < 1e-8


def test_tabulated_styles_match(tmp_path):
    """pair_style table + angle_style table: within their interpolation errors."""
    net = compressedNetwork()
    e = checkConfiguration(net)
    ylmp.export(net, str(tmp_path), pairStyle="table", angleStyle="table", tablePoints=100001,
                angleTablePoints=18001)
    E, F = runLammps(str(tmp_path))
    assert E["evdwl"] == pytest.approx(e["contact"], rel=1e-8)
    assert E["eangle"] == pytest.approx(e["bend"], rel=1e-6)
    assert relError(F, net.forces()) < 1e-6


def threeNodes(deviation):
    """One 3-node fiber bent by `deviation` rad from straight, bonds exactly D, in a big box."""
    a = 0.5 * deviation
    pos = np.array([[5 - math.cos(a), 5 + math.sin(a), 5], [5, 5, 5], [5 + math.cos(a), 5 + math.sin(a), 5]])
    return yadefiber.FiberNetwork(pos, [0, 3], cellSize=[10, 10, 10], KB=2.0)


@pytest.mark.parametrize("deviation", [1e-4, 3e-4])
def test_angle_harmonic_clamp_and_table_fix(tmp_path, deviation):
    """Measures the trap documented in docs/LAMMPS.md: within 1e-3 rad of straight, LAMMPS's
    angle harmonic gives the exact energy but a bending force scaled by sin(pi-theta)/1e-3; the
    exported angle table compensates it. Our force is checked against the analytic KB dth / D."""
    net = threeNodes(deviation)
    Fo = net.forces()
    assert np.abs(Fo[0]).max() * net.D == pytest.approx(net.KB * deviation, rel=1e-6)
    ylmp.export(net, str(tmp_path / "h"), pairStyle="python", angleStyle="harmonic")
    E, F = runLammps(str(tmp_path / "h"))
    assert E["eangle"] == pytest.approx(net.energy()["bend"], rel=1e-8)
    np.testing.assert_allclose(F, Fo * math.sin(deviation) / ylmp.LAMMPS_SIN_CLAMP, rtol=0,
                               atol=1e-8 * np.abs(Fo).max())
    ylmp.export(net, str(tmp_path / "t"), pairStyle="python", angleStyle="table", angleTablePoints=18001)
    E, F = runLammps(str(tmp_path / "t"))
    assert relError(F, Fo) < 1e-6


def test_dump_and_energy_readers(tmp_path):
    text = "x\nFIBER_ENERGY 1.5 0.25 0.5 0.75\n"
    assert ylmp.readEnergies(text) == {"pe": 1.5, "ebond": 0.25, "eangle": 0.5, "evdwl": 0.75}
    p = tmp_path / "d"
    p.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
                 "ITEM: ATOMS id fx fy fz\n2 4 5 6\n1 1 2 3.5\n")
    d = ylmp.readDump(str(p))
    assert list(d["id"]) == [1, 2] and list(d["fz"]) == [3.5, 6.0]


def test_export_rejects_what_it_cannot_express(tmp_path):
    net = compressedNetwork()
    with pytest.raises(ValueError, match="pairStyle"):
        ylmp.export(net, str(tmp_path), pairStyle="lepton")
    pos = np.array(net.pos)
    L = net.cellSize[0]
    lower = yadefiber.FiberNetwork(pos, net.fiberOffsets, hSize=[[L, 0, 0], [0.2 * L, L, 0], [0, 0, L]])
    with pytest.raises(ValueError, match="upper triangular"):
        ylmp.export(lower, str(tmp_path))


def test_default_angle_style_is_the_faithful_table(tmp_path):
    """export() without angleStyle writes the compensated angle table, so a triple 1e-4 rad from
    straight gets its exact bending force (angle harmonic gives 0.1 of it, test above)."""
    net = threeNodes(1e-4)
    paths = ylmp.export(net, str(tmp_path), pairStyle="python", angleTablePoints=18001)
    script = open(paths["input"]).read()
    assert "angle_style table linear 18001" in script and "angle_style harmonic" not in script
    E, F = runLammps(str(tmp_path))
    assert relError(F, net.forces()) < 1e-6
