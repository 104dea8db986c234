"""Cross-links from Python: FiberNetwork.crossLink and its attributes, bad input refused, the
bonds kept by copy(), sortFibers(), pickle, yadefiber.state and the compressor's checkpoints,
and the LAMMPS export (fix restrain, K = KX/(2 D^2)) against our energy and forces when `lmp`
is installed. Runs in /usr/bin/python3 and inside yade (tests/python/run_in_yade.py)."""
import math
import os
import pickle
import shutil
import subprocess

import numpy as np
import pytest

import yadefiber
import yadefiber.compress as C
import yadefiber.lammps as ylmp
from yadefiber import state

LMP = shutil.which("lmp")


def bonded(seed=3, shake=0.05, KX=2.0):
    """A compressed random network, every contact cross-linked, then shaken (bonds strained)."""
    net = yadefiber.FiberNetwork.random(30, 8, 0.45, seed=seed, KS=3.0, KB=1.0, KI=2.0)
    made = net.crossLink(fraction=1.0, KX=KX)
    assert made == net.numCrossLinks > 10
    rng = np.random.default_rng(seed)
    net.pos[:] += rng.uniform(-shake, shake, net.pos.shape)
    return net


def test_cross_link_all_contacts_and_attributes():
    net = yadefiber.FiberNetwork.random(30, 8, 0.45, seed=3)
    c = net.contacts()
    assert net.numCrossLinks == 0 and net.crossLinks.shape == (0, 2) and net.KX == 1.0
    e0 = net.energy()
    assert e0["crosslink"] == 0.0
    made = net.crossLink()
    assert made == c["numContacts"] == net.numCrossLinks
    pairs = net.crossLinks
    assert pairs.dtype == np.int64 and pairs.shape == (made, 2) and (pairs[:, 0] < pairs[:, 1]).all()
    # rest lengths are the distances now, below the effective diameter: no bond force yet
    np.testing.assert_array_equal(net.crossLinkRestLengths, net.crossLinkLengths())
    assert (net.crossLinkRestLengths < 0.996 * net.D).all()
    e = net.energy()
    assert e["crosslink"] == 0.0 and e["total"] == e0["total"]
    # each contact is bonded at one of its close pairs
    L = np.asarray(net.cellSize)

    def dist(i, j):  # minimum image (cubic cell)
        d = net.pos[j] - net.pos[i]
        return np.linalg.norm(d - L * np.round(d / L))

    closePairs = {(int(i), int(j)) for i, j in net.neighborPairs() if dist(i, j) < 0.996 * net.D}
    assert {tuple(p) for p in pairs.tolist()} <= closePairs
    assert net.crossLink() == 0  # all bonded already


def test_memory_counts_the_bonds():
    net = bonded()
    plain = net.copy()
    plain.clearCrossLinks()
    plain.forces()
    before = plain.memoryBytes()
    made = plain.crossLink(fraction=1.0)
    plain.forces()
    assert made > 0
    # each bond's record (two node numbers and r0), at least, and its rows seen from both nodes
    assert plain.memoryBytes() - before >= made * (2 * 8 + 8)


def test_energy_forces_and_per_fiber_terms():
    net = bonded(KX=2.0)
    e = net.energy()
    r, r0 = net.crossLinkLengths(), net.crossLinkRestLengths
    assert e["crosslink"] == pytest.approx(0.5 * 2.0 * np.sum(((r - r0) / net.D) ** 2), rel=1e-12)
    assert e["total"] == pytest.approx(e["stretch"] + e["bend"] + e["contact"] + e["crosslink"], rel=1e-14)
    per = net.fiberEnergies()
    assert per.shape == (net.numFibers, 4)
    np.testing.assert_allclose(per.sum(axis=0), [e["stretch"], e["bend"], e["contact"], e["crosslink"]], rtol=1e-12)
    F = net.forces()
    bare = net.copy()
    bare.clearCrossLinks()
    assert bare.numCrossLinks == 0 and bare.KX == 2.0 and bare.energy()["crosslink"] == 0.0
    assert not np.array_equal(F, bare.forces())
    # the KX term scales the bonds' share of the forces
    net.KX = 4.0
    np.testing.assert_allclose(net.forces() - bare.forces(), 2 * (F - bare.forces()), rtol=1e-9, atol=1e-12)


def test_fraction_and_seed_choose_reproducibly():
    base = yadefiber.FiberNetwork.random(30, 8, 0.45, seed=3)
    C_ = base.contacts()["numContacts"]
    picks = []
    for seed in (5, 5, 6):
        n = base.copy()
        assert n.crossLink(fraction=0.5, seed=seed) == round(0.5 * C_)
        picks.append(n.crossLinks.tolist())
    assert picks[0] == picks[1] and picks[0] != picks[2]
    n = base.copy()
    assert n.crossLink(fraction=0.0) == 0 and n.numCrossLinks == 0
    self_ = sum(1 for c in base.contacts()["contacts"] if c[2] == c[3])
    n = base.copy()
    assert n.crossLink(selfContacts=False) == C_ - self_


@pytest.mark.parametrize("kw, name", [
    (dict(fraction=-0.1), "fraction"), (dict(fraction=1.5), "fraction"), (dict(fraction=float("nan")), "fraction"),
    (dict(KX=-1.0), "KX"), (dict(KX=float("inf")), "KX"), (dict(seed=-1), "seed"), (dict(seed=1.5), "seed"),
    (dict(seed="a"), "seed"), (dict(effectiveDiameter=1.5), "effectiveDiameter"),
])
def test_bad_input_is_refused_and_changes_nothing(kw, name):
    net = yadefiber.FiberNetwork.random(30, 8, 0.45, seed=3)
    with pytest.raises(ValueError, match=name):
        net.crossLink(**kw)
    assert net.numCrossLinks == 0 and net.KX == 1.0


def test_bad_attributes_and_pairs_are_refused():
    net = yadefiber.FiberNetwork.random(10, 8, 0.3, seed=3)
    with pytest.raises(ValueError, match="KX"):
        net.KX = -2.0
    with pytest.raises(TypeError, match="KX"):
        net.KX = "a"
    with pytest.raises(TypeError, match="unknown|fractoin"):
        net.crossLink(fractoin=0.5)
    with pytest.raises(ValueError, match=r"crossLinks\[0\]"):
        net.setCrossLinks([[3, 3]])
    with pytest.raises(ValueError, match=r"pairs\[1\]"):
        net.setCrossLinks([[0, 9], [0, net.numNodes]])
    with pytest.raises(ValueError, match="bonded already"):
        net.setCrossLinks([[0, 9], [0, 9]])
    with pytest.raises(ValueError, match="restLengths"):
        net.setCrossLinks([[0, 9]], [0.5, 0.6])
    with pytest.raises(ValueError, match="rest length"):
        net.setCrossLinks([[0, 9]], [-0.5])
    assert net.numCrossLinks == 0
    net.setCrossLinks([[0, 9], [1, 20]], [0.5, 0.75])
    assert net.crossLinks.tolist() == [[0, 9], [1, 20]] and net.crossLinkRestLengths.tolist() == [0.5, 0.75]


def test_copy_sort_and_pickle_keep_the_bonds():
    net = bonded()
    F = net.forces()
    for other in (net.copy(), pickle.loads(pickle.dumps(net))):
        np.testing.assert_array_equal(other.crossLinks, net.crossLinks)
        np.testing.assert_array_equal(other.crossLinkRestLengths, net.crossLinkRestLengths)
        assert other.KX == net.KX
        np.testing.assert_array_equal(other.forces(), F)
    # sortFibers renumbers nodes: the bonds follow them (the same bonded positions, energy)
    s = net.copy()
    s.sortFibers()
    before = {frozenset((tuple(net.pos[i]), tuple(net.pos[j]))) for i, j in net.crossLinks}
    after = {frozenset((tuple(s.pos[i]), tuple(s.pos[j]))) for i, j in s.crossLinks}
    assert before == after
    assert s.energy()["crosslink"] == pytest.approx(net.energy()["crosslink"], rel=1e-12)


def test_state_and_checkpoint_round_trip_exactly(tmp_path):
    net = bonded()
    d = state.networkState(net)
    assert d["crossLinks"].shape == (net.numCrossLinks, 2) and d["settings"]["KX"] == 2.0
    back = state.networkFromState(d)
    C.saveCheckpoint(str(tmp_path / "c.npz"), net)
    loaded, _ = C.loadCheckpoint(str(tmp_path / "c.npz"))
    for other in (back, loaded):
        np.testing.assert_array_equal(other.crossLinks, net.crossLinks)
        np.testing.assert_array_equal(other.crossLinkRestLengths, net.crossLinkRestLengths)
        assert other.KX == net.KX
        np.testing.assert_array_equal(other.forces(), net.forces())
    # a state written before cross-links existed gives a network without
    old = {k: v for k, v in d.items() if not k.startswith("crossLink")}
    old["settings"] = {k: v for k, v in d["settings"].items() if k != "KX"}
    assert state.networkFromState(old).numCrossLinks == 0


def test_lammps_export_writes_the_restraints(tmp_path):
    net = bonded(KX=3.0)
    paths = ylmp.export(net, str(tmp_path), pairStyle="python", angleStyle="table", angleTablePoints=18001)
    assert paths["crossLinks"] == net.numCrossLinks
    text = open(os.path.join(str(tmp_path), "fiber.crosslinks")).read()
    bonds = [l.split() for l in text.splitlines() if l.strip().startswith("bond ")]
    assert len(bonds) == net.numCrossLinks
    got = np.array([[int(b[1]) - 1, int(b[2]) - 1] for b in bonds])
    np.testing.assert_array_equal(got, net.crossLinks)
    K = np.array([float(b[3]) for b in bonds])
    assert (K == 3.0 / (2 * net.D ** 2)).all() and all(float(b[4]) == float(b[3]) for b in bonds)
    np.testing.assert_array_equal([float(b[5]) for b in bonds], net.crossLinkRestLengths)
    np.testing.assert_array_equal([float(b[6]) for b in bonds], net.crossLinkRestLengths)
    script = open(paths["input"]).read()
    assert "include fiber.crosslinks" in script and "fix_modify crosslinks energy yes" in text
    # the data file keeps one bond type: the stretch bonds alone
    data = open(paths["data"]).read()
    assert "1 bond types" in data


@pytest.mark.skipif(LMP is None, reason="LAMMPS executable `lmp` not found (Debian package lammps)")
def test_lammps_energy_and_forces_match(tmp_path):
    net = bonded(KX=3.0)
    e = net.energy()
    assert e["crosslink"] > 1e-3
    ylmp.export(net, str(tmp_path), pairStyle="python", angleStyle="table", angleTablePoints=180001)
    env = dict(os.environ, PYTHONPATH=str(tmp_path), OMP_NUM_THREADS="1")
    r = subprocess.run([LMP, "-in", "in.fiber", "-log", "log.lammps"], cwd=str(tmp_path), env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    E = ylmp.readEnergies(r.stdout)
    assert E["ecrosslink"] == pytest.approx(e["crosslink"], rel=1e-10)
    assert E["evdwl"] == pytest.approx(e["contact"], rel=1e-8)  # (the cross-linked pairs' Hertz included)
    assert E["pe"] == pytest.approx(e["total"], rel=1e-6)
    d = ylmp.readDump(os.path.join(str(tmp_path), "fiber.forces"))
    F = np.c_[d["fx"], d["fy"], d["fz"]]
    Fo = net.forces()
    assert np.abs(F - Fo).max() / np.abs(Fo).max() < 1e-6
    # the cross-links are in them: without, LAMMPS's forces would differ
    bare = net.copy()
    bare.clearCrossLinks()
    assert np.abs(F - bare.forces()).max() / np.abs(Fo).max() > 1e-3


def test_yade_mirror_exposes_the_bonds(O):
    from yadefiber import yadeview
    net = bonded()
    assert yadeview.crossLinkIds(net) == []  # (not mirrored yet)
    ids = yadeview.mirror(net)
    pairs = yadeview.crossLinkIds(net)
    assert pairs == [(ids[int(i)], ids[int(j)]) for i, j in net.crossLinks]
    for (a, b), (i, j) in zip(pairs, net.crossLinks):
        np.testing.assert_array_equal([O.bodies[a].state.pos[k] for k in range(3)], net.pos[i])
        np.testing.assert_array_equal([O.bodies[b].state.pos[k] for k in range(3)], net.pos[j])
    data = yadeview.addPlotData(net)
    assert data["crosslink"] == net.energy()["crosslink"] > 0
