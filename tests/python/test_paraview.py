"""yadefiber.paraview: the files are read back with VTK's own readers and checked against the network:
points, polylines, fiber ids, fields, the cell and the .pvd series. Runs in python3 and in yade."""
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import yadefiber
from yadefiber.compress import FiberIsoCompressor, densitySchedule

vtk = pytest.importorskip("vtk")
from vtk.util import numpy_support as ns  # noqa: E402

from yadefiber import paraview  # noqa: E402


def arr(x):
    return np.array([[x[i, j] for j in range(3)] for i in range(3)]) if not isinstance(x, np.ndarray) else np.array(x)


def tilted(seed=3):
    """A dense random network in a triclinic cell: long fibers, many cross the cell faces."""
    net = yadefiber.FiberNetwork.random(12, 8, 0.3, seed=seed)
    h = arr(net.hSize)
    h[0, 1] = 0.2 * h[0, 0]
    h[1, 2] = -0.15 * h[1, 1]
    net.deformCell(h.tolist(), "none")
    return net


def readPolyData(path):
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(path)
    r.Update()
    pd = r.GetOutput()
    pts = ns.vtk_to_numpy(pd.GetPoints().GetData())
    lines = []
    ca = pd.GetLines()
    ca.InitTraversal()
    idl = vtk.vtkIdList()
    while ca.GetNextCell(idl):
        lines.append([idl.GetId(k) for k in range(idl.GetNumberOfIds())])
    point = {pd.GetPointData().GetArrayName(k): ns.vtk_to_numpy(pd.GetPointData().GetArray(k))
             for k in range(pd.GetPointData().GetNumberOfArrays())}
    fiber = ns.vtk_to_numpy(pd.GetCellData().GetArray("fiber"))
    field = {pd.GetFieldData().GetArrayName(k): pd.GetFieldData().GetArray(k).GetValue(0)
             for k in range(pd.GetFieldData().GetNumberOfArrays())}
    return pts, lines, point, fiber, field


def readCell(path):
    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(path)
    r.Update()
    g = r.GetOutput()
    return g, ns.vtk_to_numpy(g.GetPoints().GetData())


def test_split_fibers_stay_in_the_cell_and_carry_their_nodes(tmp_path):
    net = tilted()
    w = paraview.FiberVTKWriter(net, str(tmp_path))
    fib, cel = w.write()
    pts, lines, point, fiber, field = readPolyData(fib)
    h = arr(net.hSize)
    pos, off, F = np.array(net.pos), np.array(net.fiberOffsets), np.array(net.forces())
    node = point["node"]
    # inside the cell box
    S = np.linalg.solve(h, pts.T).T
    assert S.min() > -1e-12 and S.max() < 1 + 1e-12
    # the test has something to split: more polylines than fibers
    assert len(lines) > net.numFibers and sorted(set(fiber.tolist())) == list(range(net.numFibers))
    # every node once, in fiber order, at its position shifted by a lattice vector; fields exact
    for f in range(net.numFibers):
        ids = [node[p] for l, fl in zip(lines, fiber) if fl == f for p in l if node[p] >= 0]
        assert ids == list(range(off[f], off[f + 1]))
    nodes = node >= 0
    k = np.linalg.solve(h, (pos[node[nodes]] - pts[nodes]).T).T
    np.testing.assert_allclose(k, np.round(k), rtol=0, atol=1e-12)
    assert np.array_equal(point["force"][nodes], F[node[nodes]])
    assert np.array_equal(point["velocity"][nodes], np.array(net.vel)[node[nodes]])
    # face points: on a face, ending one polyline and starting the next of the same fiber
    faces = np.flatnonzero(~nodes)
    assert len(faces) >= 2
    Sf = S[faces]
    assert np.all(np.min(np.minimum(np.abs(Sf), np.abs(Sf - 1)), axis=1) < 1e-12)
    for l0, l1, f0, f1 in zip(lines, lines[1:], fiber, fiber[1:]):
        if f0 == f1:
            assert node[l0[-1]] == -1 and node[l1[0]] == -1
            d = np.linalg.solve(h, pts[l0[-1]] - pts[l1[0]])
            np.testing.assert_allclose(d, np.round(d), atol=1e-12)
            assert np.abs(np.round(d)).sum() >= 1
    # no line across the box: every drawn segment no longer than the longest bond
    bonds = max(np.linalg.norm(pos[i + 1] - pos[i]) for f in range(net.numFibers) for i in range(off[f], off[f + 1] - 1))
    for l in lines:
        assert max(np.linalg.norm(pts[a] - pts[b]) for a, b in zip(l, l[1:])) <= bonds * (1 + 1e-12)
    assert field["time"] == 0.0


def test_node_energies_sum_to_the_network_energy(tmp_path):
    net = tilted()
    e = net.energy()
    assert e["contact"] > 0 and e["bend"] > 0 and e["stretch"] > 0
    E = paraview.nodeEnergies(net)
    for k, name in enumerate(("stretch", "bend", "contact")):
        assert E[:, k].sum() == pytest.approx(e[name], rel=1e-12)
    fib, _ = paraview.FiberVTKWriter(net, str(tmp_path)).write()
    pts, lines, point, fiber, field = readPolyData(fib)
    nodes = point["node"] >= 0
    assert point["energy"][nodes].sum() == pytest.approx(e["total"], rel=1e-12)
    np.testing.assert_array_equal(point["contactEnergy"][nodes], E[point["node"][nodes], 2])


def test_unwrapped_mode_and_the_cell(tmp_path):
    net = tilted()
    fib, cel = paraview.FiberVTKWriter(net, str(tmp_path), mode="unwrapped").write(time=2.5, fieldData={"rho": 0.3})
    pts, lines, point, fiber, field = readPolyData(fib)
    assert len(lines) == net.numFibers and list(fiber) == list(range(net.numFibers))
    assert np.array_equal(pts, np.array(net.pos)) and list(point["node"]) == list(range(net.numNodes))
    assert field == {"time": 2.5, "rho": 0.3}
    g, corners = readCell(cel)
    assert g.GetNumberOfCells() == 1 and g.GetCellType(0) == vtk.VTK_HEXAHEDRON
    h = arr(net.hSize)
    a, b, c = h[:, 0], h[:, 1], h[:, 2]
    np.testing.assert_allclose(corners, [0 * a, a, a + b, b, c, a + c, a + b + c, b + c], rtol=0, atol=1e-12)
    assert abs(vtk.vtkMeshQuality.HexVolume(g.GetCell(0))) == pytest.approx(net.volume, rel=1e-12)


def test_pvd_series_over_a_compression(tmp_path):
    net = yadefiber.FiberNetwork.random(10, 8, 0.05, seed=4)
    w = paraview.FiberVTKWriter(net, str(tmp_path / "vtk"), name="comp")
    comp = FiberIsoCompressor(net, relax="quench", tolerance=1e-6, maxSteps=400, onIncrement=w)
    rows = list(comp.compress(densitySchedule(net.density, 0.07, 0.12)))
    assert len(rows) == 3 and len(w.frames) == 3
    root = ET.parse(w.pvd).getroot()
    ds = root.find("Collection").findall("DataSet")
    assert [(float(d.get("timestep")), d.get("part")) for d in ds] == [(1.0, "0"), (1.0, "1"), (2.0, "0"),
                                                                      (2.0, "1"), (3.0, "0"), (3.0, "1")]
    for d in ds:
        assert os.path.exists(str(tmp_path / "vtk" / d.get("file")))
    for (t, fib, cel), row in zip(w.frames, rows):
        _, _, _, _, field = readPolyData(str(tmp_path / "vtk" / fib))
        assert field["density"] == row["density"] and field["pressure"] == row["pressure"]
        _, corners = readCell(str(tmp_path / "vtk" / cel))
        # the cell of that increment: volume = fiber volume / density
        V = abs(np.linalg.det(np.array([corners[1], corners[3], corners[4]]).T))
        assert V == pytest.approx(net.volume * net.density / row["density"], rel=1e-12)
    pts, lines, point, *_ = readPolyData(str(tmp_path / "vtk" / w.frames[-1][1]))
    nodes = point["node"] >= 0
    assert np.array_equal(point["force"][nodes], np.array(net.forces())[point["node"][nodes]])


def test_writer_refuses_bad_input(tmp_path):
    net = yadefiber.FiberNetwork.random(3, 5, 0.05, seed=1)
    with pytest.raises(ValueError, match="mode"):
        paraview.FiberVTKWriter(net, str(tmp_path), mode="wrapped")
    with pytest.raises(TypeError, match="FiberNetwork"):
        paraview.FiberVTKWriter([[0, 0, 0]], str(tmp_path))
    w = paraview.FiberVTKWriter(net, str(tmp_path))
    w.write(time=1.0)
    with pytest.raises(ValueError, match="time"):
        w.write(time=1.0)
    with pytest.raises(ValueError, match="time"):
        w.write(time=float("nan"))


def readLinks(path):
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(path)
    r.Update()
    pd = r.GetOutput()
    cd = pd.GetCellData()
    return (ns.vtk_to_numpy(pd.GetPoints().GetData()), pd.GetNumberOfLines(),
            {cd.GetArrayName(k): ns.vtk_to_numpy(cd.GetArray(k)) for k in range(cd.GetNumberOfArrays())})


@pytest.mark.parametrize("mode", ["split", "unwrapped"])
def test_cross_links_are_drawn_as_bonds_with_their_lengths_and_energy(tmp_path, mode):
    net = tilted()
    yadefiber.FireIntegrator(tolerance=1e-3).run(net, 2000)
    assert net.crossLink(fraction=1.0, KX=2.0, seed=0) >= 5
    h = arr(net.hSize)
    net.deformCell((h @ np.diag([1.03, 0.98, 1.0])).tolist(), "nodes")  # stretch and squeeze the bonds
    e = net.energy()["crosslink"]
    assert e > 0
    w = paraview.FiberVTKWriter(net, str(tmp_path), mode=mode)
    w.write()
    assert w.linkFiles == ["fibers_links_000000.vtp"]
    P, nLines, cell = readLinks(str(tmp_path / w.linkFiles[0]))
    links, pos, H = np.asarray(net.crossLinks), np.asarray(net.pos), arr(net.hSize)
    assert nLines == net.numCrossLinks == len(links)
    np.testing.assert_array_equal(cell["node"], links[:, 0])
    np.testing.assert_array_equal(cell["partner"], links[:, 1])
    a, b = P[0::2], P[1::2]
    # each segment is the bond: its length is the core's, and its ends are images of the two nodes
    assert np.linalg.norm(b - a, axis=1) == pytest.approx(np.asarray(net.crossLinkLengths()), rel=1e-12)
    for end, node in ((a, links[:, 0]), (b, links[:, 1])):
        f = np.linalg.solve(H, (end - pos[node]).T).T
        assert np.abs(f - np.round(f)).max() < 1e-9
    fa = np.linalg.solve(H, a.T).T
    if mode == "split":
        assert fa.min() >= 0 and fa.max() < 1
    else:
        np.testing.assert_array_equal(a, pos[links[:, 0]])
    assert cell["energy"].sum() == pytest.approx(e, rel=1e-12)
    assert cell["extension"] == pytest.approx((cell["length"] - cell["restLength"]) / net.D, rel=1e-12)
    ds = ET.parse(w.pvd).getroot().find("Collection").findall("DataSet")
    assert [(d.get("part"), d.get("file")) for d in ds][2] == ("2", "fibers_links_000000.vtp")
