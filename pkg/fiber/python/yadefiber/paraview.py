"""ParaView output of a :class:`FiberNetwork`: fibers as polylines, per-node fields, the cell, a ``.pvd`` time series.

Written with the VTK library (Debian's ``python3-vtk9``, the library YADE's own VTK recorders use), as VTK's
XML formats (binary, compressed):

* ``<name>_NNNNNN.vtp`` (vtkPolyData): each fiber as polylines, with the cell data ``fiber`` (fiber id,
  int) and the point data ``node`` (node id; -1 for a point added where a fiber crosses a cell face),
  ``force`` (-dE/dx, vector, K/D), ``velocity`` (vector), ``energy`` and its parts ``stretchEnergy``,
  ``bendEnergy``, ``contactEnergy`` (scalar, units of K; see :func:`nodeEnergies`). Field data: ``time``
  and any numbers given to :meth:`FiberVTKWriter.write` (e.g. a compression row: density, pressure, ...).
* ``<name>_cell_NNNNNN.vtu`` (vtkUnstructuredGrid): the periodic cell as one hexahedron with corners
  0, a, a+b, b, c, a+c, a+b+c, b+c (a, b, c the columns of ``net.hSize``).
* ``<name>_links_NNNNNN.vtp`` (vtkPolyData), for a frame of a cross-linked network: each bond as a line
  from its first node to the nearest image of its second (:func:`crossLinkSegments`), with the cell data
  ``node``, ``partner``, ``restLength``, ``length`` (D), ``extension`` ((r - r0)/D) and ``energy``
  (K_X/2 extension^2, units of K; the fibers file's ``energy`` leaves the bonds out).
* ``<name>.pvd``: the collection (ParaView's time series) of all frames written so far, parts 0 (fibers),
  1 (cell) and 2 (cross-links, where there are any); rewritten atomically after every frame. Open it in
  ParaView.

Two ways to draw fibers that leave the cell (``mode``):

* ``'split'`` (default): every fiber wrapped into the cell and cut cleanly where it crosses a cell face:
  the crossing point is added at the face on both sides (fields interpolated linearly along the bond, node
  id -1), so that a fiber is one or more polylines inside the cell box, never a line across the box.
* ``'unwrapped'``: each fiber as one polyline at the network's own unwrapped positions (``net.pos``), which
  may lie outside the cell box.

Usage (plain ``python3`` or a yade script)::

    import yadefiber
    from yadefiber.compress import FiberIsoCompressor, densitySchedule
    from yadefiber.paraview import FiberVTKWriter
    net = yadefiber.FiberNetwork.random(nFibers=20, alpha=8, density=0.05, seed=1)
    writer = FiberVTKWriter(net, 'vtk')        # then open vtk/fibers.pvd in ParaView
    comp = FiberIsoCompressor(net, maxSteps=2000, onIncrement=writer)   # one frame per increment
    rows = list(comp.compress(densitySchedule(net.density, 0.07, 0.1)))
    print(len(writer.frames))

In a yade script, a frame per engine iteration: ``O.engines += [PyRunner(command='writer.write(time=O.iter)',
iterPeriod=1)]`` after ``writer = FiberVTKWriter(net, 'vtk')`` in ``__main__``.
"""
import math
import os
import xml.etree.ElementTree as ET

import numpy as np

__all__ = ["FiberVTKWriter", "fiberPolylines", "nodeEnergies", "cellGrid", "crossLinkSegments"]

MODES = ("split", "unwrapped")


def _vtk():
    try:
        import vtk
        from vtk.util import numpy_support
    except ImportError as e:
        raise ImportError("yadefiber.paraview needs the VTK library: apt-get install python3-vtk9 (%s)" % e) from None
    return vtk, numpy_support


def _h(net):
    return np.array([[float(net.hSize[i][j]) if isinstance(net.hSize, np.ndarray) else float(net.hSize[i, j])
                      for j in range(3)] for i in range(3)])


def _minImage(h, d):
    """The images of the vectors d (rows) nearest in fractional coordinates, as the core's minimum
    image (exact for vectors shorter than half the cell's width)."""
    f = np.linalg.solve(h, np.asarray(d, dtype=float).T).T
    return (f - np.round(f)) @ h.T


def _checkNetwork(net):
    from ._yadefiber import FiberNetwork
    if not isinstance(net, FiberNetwork):
        raise TypeError("yadefiber.paraview: net must be a yadefiber.FiberNetwork, not %s" % type(net).__name__)


def nodeEnergies(net):
    """(N, 3) numpy: stretch, bend and contact energy of each node (units of K), the network's energy split
    over its nodes: a bond's stretch energy half to each end, a triple's bending energy to its middle node,
    a contact pair's Hertz energy half to each node (pairs of the neighbour list closer than D, minimum
    image; consecutive nodes excluded, as in the model). The columns sum to ``net.energy()``'s terms."""
    _checkNetwork(net)
    pos = np.array(net.pos, dtype=float)
    off = np.asarray(net.fiberOffsets, dtype=np.int64)
    n = len(pos)
    D, KS, KB, KI = float(net.D), float(net.KS), float(net.KB), float(net.KI)
    out = np.zeros((n, 3))
    last = np.zeros(n, dtype=bool)
    last[off[1:] - 1] = True        # no bond from the last node of a fiber to the next fiber's first
    first = np.zeros(n, dtype=bool)
    first[off[:-1]] = True
    i = np.flatnonzero(~last[:-1])  # bonds (i, i+1)
    r = np.linalg.norm(pos[i + 1] - pos[i], axis=1)
    es = 0.5 * KS * (1.0 - r / D) ** 2
    np.add.at(out[:, 0], i, 0.5 * es)
    np.add.at(out[:, 0], i + 1, 0.5 * es)
    m = np.flatnonzero(~first & ~last)  # middle nodes of triples
    a, b = pos[m - 1] - pos[m], pos[m + 1] - pos[m]
    theta = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))
    out[m, 1] = 0.5 * KB * (theta - math.pi) ** 2
    net.forces()  # brings the neighbour list up to date
    pairs = np.asarray(net.neighborPairs(), dtype=np.int64).reshape(-1, 2)
    if len(pairs):
        p, q = pairs[:, 0], pairs[:, 1]
        fiber = np.searchsorted(off, np.arange(n), side="right") - 1
        keep = ~((q == p + 1) & (fiber[p] == fiber[q]))
        p, q = p[keep], q[keep]
        d = _minImage(_h(net), pos[q] - pos[p])
        r = np.linalg.norm(d, axis=1)
        c = r < D
        ec = 0.5 * KI * (1.0 - r[c] / D) ** 2.5
        np.add.at(out[:, 2], p[c], 0.5 * ec)
        np.add.at(out[:, 2], q[c], 0.5 * ec)
    return out


def _pieces(S):
    """Cut the unwrapped fractional path S (M, 3) into pieces each inside one image cell: a list of
    (image, [(segment index, t)]) with t in [0, 1) along segment (index, index+1); nodes are t = 0.
    A face crossing ends a piece and starts the next at the same point."""
    pieces = []
    cur = [(0, 0.0)]
    img = None
    for j in range(len(S) - 1):
        a, b = S[j], S[j + 1]
        ts = []
        for dim in range(3):
            if b[dim] == a[dim]:
                continue
            lo, hi = sorted((a[dim], b[dim]))
            ts.extend((mInt - a[dim]) / (b[dim] - a[dim]) for mInt in range(int(math.floor(lo)) + 1,
                                                                          int(math.floor(hi)) + 1))
        prev = 0.0
        for t in sorted(t for t in ts if 0.0 < t < 1.0) + [1.0]:
            if t - prev <= 1e-15 and t < 1.0:
                continue  # two faces crossed at once (an edge or corner): one cut
            mid = tuple(int(v) for v in np.floor(a + 0.5 * (prev + t) * (b - a)))
            if img is None:
                img = mid
            elif mid != img:
                if prev > 0.0:
                    cur.append((j, prev))       # end of the old piece, at the face
                pieces.append((img, cur))
                img = mid
                cur = [(j, prev)]               # the new one starts at the same point
            prev = t
        cur.append((j + 1, 0.0))
    pieces.append((img, cur))
    return [(i, c) for i, c in pieces if len(c) >= 2]


def fiberPolylines(net, mode="split"):
    """The fibers as polylines: a list of (fiber id, points (P, 3), node ids (P,), weights (P, 2), pairs (P, 2))
    where a point is ``(1 - w) x_a + w x_b`` for the node pair (a, b) of its row (a == b for a node), shifted
    into the cell in ``'split'`` mode. Node ids are -1 for points added at cell faces."""
    _checkNetwork(net)
    if mode not in MODES:
        raise ValueError("yadefiber.paraview: mode=%r; allowed: %s" % (mode, ", ".join(repr(m) for m in MODES)))
    pos = np.array(net.pos, dtype=float)
    off = np.asarray(net.fiberOffsets, dtype=np.int64)
    h = _h(net)
    out = []
    if mode == "unwrapped":
        for f in range(len(off) - 1):
            idx = np.arange(off[f], off[f + 1])
            out.append((f, pos[idx], idx, np.zeros(len(idx)), np.c_[idx, idx]))
        return out
    S = np.linalg.solve(h, pos.T).T
    K = np.floor(S)
    for f in range(len(off) - 1):
        a, b = int(off[f]), int(off[f + 1])
        Kf = K[a:b]
        if (Kf == Kf[0]).all():  # inside one image cell: shift the whole fiber
            idx = np.arange(a, b)
            out.append((f, pos[a:b] - Kf[0] @ h.T, idx, np.zeros(b - a), np.c_[idx, idx]))
            continue
        for img, pts in _pieces(S[a:b]):
            shift = np.array(img, dtype=float) @ h.T
            P, ids, w, pr = [], [], [], []
            for j, t in pts:
                na, nb = a + j, a + min(j + 1, b - a - 1)
                if t == 0.0:
                    P.append(pos[na] - shift)
                    ids.append(na)
                    w.append(0.0)
                    pr.append((na, na))
                else:
                    P.append(pos[na] + t * (pos[nb] - pos[na]) - shift)
                    ids.append(-1)
                    w.append(t)
                    pr.append((na, nb))
            out.append((f, np.array(P), np.array(ids, dtype=np.int64), np.array(w), np.array(pr, dtype=np.int64)))
    return out


def crossLinkSegments(net, mode="split"):
    """The cross-links of ``net`` as segments: (P, link) with P (2M, 3) the end points of bond k at rows
    2k, 2k + 1. A bond (i, j) runs from node i to the nearest image of node j; in ``'split'`` mode node i
    is first wrapped into the cell, so a bond across a cell face reaches out of the box by less than its
    length."""
    links = np.asarray(net.crossLinks, dtype=np.int64).reshape(-1, 2)
    pos = np.asarray(net.pos, dtype=float)
    h = _h(net)
    a = pos[links[:, 0]]
    if mode == "split":
        a = a - np.floor(np.linalg.solve(h, a.T).T) @ h.T
    P = np.empty((2 * len(links), 3))
    P[0::2], P[1::2] = a, a + _minImage(h, pos[links[:, 1]] - pos[links[:, 0]])
    return P, links


def _linkPolydata(net, mode):
    vtk, ns = _vtk()
    P, links = crossLinkSegments(net, mode)
    r = np.asarray(net.crossLinkLengths(), dtype=float)
    r0 = np.asarray(net.crossLinkRestLengths, dtype=float)
    ext = (r - r0) / net.D
    pd = vtk.vtkPolyData()
    pts = vtk.vtkPoints()
    pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(P), deep=True))
    pd.SetPoints(pts)
    cells = vtk.vtkCellArray()
    for k in range(len(links)):
        cells.InsertNextCell(2)
        cells.InsertCellPoint(2 * k)
        cells.InsertCellPoint(2 * k + 1)
    pd.SetLines(cells)
    for name, X in (("node", links[:, 0].copy()), ("partner", links[:, 1].copy()), ("restLength", r0),
                    ("length", r), ("extension", ext), ("energy", 0.5 * float(net.KX) * ext ** 2)):
        arr = ns.numpy_to_vtk(np.ascontiguousarray(X), deep=True)
        arr.SetName(name)
        pd.GetCellData().AddArray(arr)
    return pd


def cellGrid(net):
    """The cell of ``net`` as a vtkUnstructuredGrid holding one hexahedron."""
    vtk, _ = _vtk()
    h = _h(net)
    a, b, c = h[:, 0], h[:, 1], h[:, 2]
    corners = [np.zeros(3), a, a + b, b, c, a + c, a + b + c, b + c]
    pts = vtk.vtkPoints()
    pts.SetDataTypeToDouble()
    for x in corners:
        pts.InsertNextPoint(*x)
    hexa = vtk.vtkHexahedron()
    for k in range(8):
        hexa.GetPointIds().SetId(k, k)
    g = vtk.vtkUnstructuredGrid()
    g.SetPoints(pts)
    g.InsertNextCell(hexa.GetCellType(), hexa.GetPointIds())
    return g


def _polydata(net, mode, fieldData):
    vtk, ns = _vtk()
    lines = fiberPolylines(net, mode)
    F = np.asarray(net.forces(), dtype=float)
    V = np.array(net.vel, dtype=float)
    E = nodeEnergies(net)
    allP = np.concatenate([l[1] for l in lines]) if lines else np.zeros((0, 3))
    ids = np.concatenate([l[2] for l in lines]) if lines else np.zeros(0, dtype=np.int64)
    w = np.concatenate([l[3] for l in lines]) if lines else np.zeros(0)
    pr = np.concatenate([l[4] for l in lines]) if lines else np.zeros((0, 2), dtype=np.int64)

    def field(X):
        return (1.0 - w)[:, None] * X[pr[:, 0]] + w[:, None] * X[pr[:, 1]]

    pd = vtk.vtkPolyData()
    pts = vtk.vtkPoints()
    pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(allP), deep=True))
    pd.SetPoints(pts)
    cells = vtk.vtkCellArray()
    fiberIds = vtk.vtkIntArray()
    fiberIds.SetName("fiber")
    start = 0
    for f, P, *_ in lines:
        cells.InsertNextCell(len(P))
        for k in range(len(P)):
            cells.InsertCellPoint(start + k)
        start += len(P)
        fiberIds.InsertNextValue(f)
    pd.SetLines(cells)
    pd.GetCellData().AddArray(fiberIds)
    Ef = field(E)
    for name, X in (("node", ids.astype(np.int64)), ("force", field(F)), ("velocity", field(V)),
                    ("energy", Ef.sum(axis=1)), ("stretchEnergy", Ef[:, 0]), ("bendEnergy", Ef[:, 1]),
                    ("contactEnergy", Ef[:, 2])):
        arr = ns.numpy_to_vtk(np.ascontiguousarray(X), deep=True)
        arr.SetName(name)
        pd.GetPointData().AddArray(arr)
    for k, v in fieldData.items():
        arr = vtk.vtkDoubleArray()
        arr.SetName(k)
        arr.InsertNextValue(float(v))
        pd.GetFieldData().AddArray(arr)
    return pd


class FiberVTKWriter(object):
    """Writes frames of a network for ParaView into ``directory`` (created): see the module doc.

    :param FiberNetwork net: the network written at every frame.
    :param str directory: output directory.
    :param str name: file name stem (default ``'fibers'``).
    :param str mode: ``'split'`` (default) or ``'unwrapped'`` (module doc).
    Attributes: ``frames``, the list of (time, fibers file, cell file) written so far; ``linkFiles``, each
    frame's cross-links file (None for a frame without cross-links); ``pvd``, the path of the collection
    file. A writer is also an ``onIncrement`` callback of
    :class:`yadefiber.compress.FiberIsoCompressor`: called with a row, it writes a frame at
    time = the row's increment number, with the row's numbers as field data.
    """

    def __init__(self, net, directory, name="fibers", mode="split"):
        """See the class doc; ValueError/TypeError naming a bad argument; ImportError without VTK."""
        _checkNetwork(net)
        if mode not in MODES:
            raise ValueError("yadefiber.paraview.FiberVTKWriter: mode=%r; allowed: %s"
                             % (mode, ", ".join(repr(m) for m in MODES)))
        if not isinstance(name, str) or not name or os.sep in name:
            raise ValueError("yadefiber.paraview.FiberVTKWriter: name=%r; allowed: a non-empty file name stem" % (name,))
        _vtk()
        self.net = net
        self.directory = str(directory)
        self.name = name
        self.mode = mode
        self.frames = []
        self.linkFiles = []
        os.makedirs(self.directory, exist_ok=True)
        self.pvd = os.path.join(self.directory, name + ".pvd")

    def write(self, time=None, fieldData=None):
        """Write one frame: the fibers (.vtp), the cell (.vtu), and the updated .pvd; returns the two paths.

        :param float time: the frame's time in the series (default: the number of frames written before);
            times must increase (ValueError otherwise).
        :param dict fieldData: numbers stored as field data of the fibers file (non-numbers are skipped)."""
        vtk, _ = _vtk()
        t = float(len(self.frames) if time is None else time)
        if not math.isfinite(t) or (self.frames and t <= self.frames[-1][0]):
            raise ValueError("yadefiber.paraview.FiberVTKWriter.write: time=%r; allowed: finite and greater than the "
                             "last frame's %r" % (time, self.frames[-1][0] if self.frames else None))
        data = {"time": t}
        for k, v in (fieldData or {}).items():
            if isinstance(v, (bool, int, float, np.integer, np.floating)) and k != "time":
                data[k] = float(v)
        k = len(self.frames)
        fib = "%s_%06d.vtp" % (self.name, k)
        cel = "%s_cell_%06d.vtu" % (self.name, k)
        wp = vtk.vtkXMLPolyDataWriter()
        wp.SetFileName(os.path.join(self.directory, fib))
        wp.SetInputData(_polydata(self.net, self.mode, data))
        wc = vtk.vtkXMLUnstructuredGridWriter()
        wc.SetFileName(os.path.join(self.directory, cel))
        wc.SetInputData(cellGrid(self.net))
        writers, links = [wp, wc], None
        if self.net.numCrossLinks:
            links = "%s_links_%06d.vtp" % (self.name, k)
            wl = vtk.vtkXMLPolyDataWriter()
            wl.SetFileName(os.path.join(self.directory, links))
            wl.SetInputData(_linkPolydata(self.net, self.mode))
            writers.append(wl)
        for w in writers:
            if w.Write() != 1:
                raise OSError("yadefiber.paraview: VTK could not write %s" % w.GetFileName())
        self.frames.append((t, fib, cel))
        self.linkFiles.append(links)
        self._writePvd()
        return os.path.join(self.directory, fib), os.path.join(self.directory, cel)

    def __call__(self, row):
        """onIncrement callback: a frame at time = row['increment'], the row's numbers as field data."""
        return self.write(time=row.get("increment"), fieldData=row)

    def _writePvd(self):
        root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
        coll = ET.SubElement(root, "Collection")
        for (t, fib, cel), links in zip(self.frames, self.linkFiles):
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part="0", file=fib)
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part="1", file=cel)
            if links:
                ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part="2", file=links)
        tmp = self.pvd + ".tmp.%d" % os.getpid()
        try:
            ET.ElementTree(root).write(tmp, xml_declaration=True, encoding="utf-8")
            os.replace(tmp, self.pvd)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
