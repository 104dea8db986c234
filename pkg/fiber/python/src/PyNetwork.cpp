// yade-fiber Python bindings: FiberNetwork.
#include "core/Contacts.hpp"
#include "core/NetworkGenerator.hpp"
#include "Converters.hpp"

#include <cmath>
#include <sstream>
#include <string>

namespace yadefiber {
namespace py {

namespace {

using NetPtr = std::shared_ptr<FiberNetwork>;

bool isSequence(bp::object o) { return PySequence_Check(o.ptr()) && !PyUnicode_Check(o.ptr()); }

FiberParams makeParams(const CallArgs& a) {
  FiberParams p;
  p.D = realFrom("D", a["D"]);
  p.KS = realFrom("KS", a["KS"]);
  p.KB = realFrom("KB", a["KB"]);
  p.KI = realFrom("KI", a["KI"]);
  p.mass = realFrom("mass", a["mass"]);
  p.validate();
  return p;
}

Mat3 hSizeFrom(bp::object hSize) {
  bp::extract<Mat3> m(hSize);
  if (!m.check()) throwBadParameter("hSize", "of Python type " + pyTypeName(hSize), "must be a 3x3 matrix of numbers");
  return m();
}

Mat3 cellSizeFrom(bp::object cellSize) {
  bp::extract<Vec3> v(cellSize);
  if (!v.check()) throwBadParameter("cellSize", "of Python type " + pyTypeName(cellSize), "must be 3 numbers");
  const Vec3 s = v();
  for (int k = 0; k < 3; ++k) requirePositive("cellSize[" + std::to_string(k) + "]", s[k]);
  return s.asDiagonal();
}

Mat3 cellFromArgs(bp::object hSize, bp::object cellSize) {
  const bool hasH = !hSize.is_none(), hasS = !cellSize.is_none();
  if (hasH == hasS)
    throwBadParameter("hSize/cellSize", hasH ? "both given" : "neither given",
                      "give exactly one: hSize (3x3 cell matrix, columns = cell vectors) or cellSize "
                      "(3 edge lengths of an orthorhombic cell)");
  return hasH ? hSizeFrom(hSize) : cellSizeFrom(cellSize);
}

std::vector<Index> offsetsFrom(bp::object o, const std::string& name = "fiberOffsets") {
  if (!isSequence(o)) throwBadType(name, o, "must be a sequence of integers");
  std::vector<Index> off;
  const Py_ssize_t n = bp::len(o);
  for (Py_ssize_t k = 0; k < n; ++k) {
    bp::object item = o[k];
    bp::extract<Index> e(item);
    if (!e.check() || PyUnicode_Check(item.ptr()))
      throwBadParameter(name, "with a non-integer entry at " + std::to_string(k), "entries must be integers");
    const double asReal = bp::extract<double>(item.attr("__float__")());
    if (static_cast<double>(e()) != asReal)
      throwBadParameter(name, "with a non-integer entry at " + std::to_string(k), "entries must be integers");
    off.push_back(e());
  }
  return off;
}

// FiberNetwork(...) and FiberNetwork.random(...) take their arguments raw (CallArgs), so that
// an unknown keyword or a value of the wrong type names the parameter; the keywords and
// defaults are those of the docstrings.
std::vector<CallArgs::Param> modelParams(std::vector<CallArgs::Param> first) {
  for (const char* k : {"D", "KS", "KB", "KI", "mass"}) first.emplace_back(k, bp::object(1.0));
  return first;
}

NetPtr makeNetwork(bp::tuple args, bp::dict kw) {
  const CallArgs a("FiberNetwork",
                   modelParams({"pos", "fiberOffsets", {"hSize", bp::object()}, {"cellSize", bp::object()}}), args, kw);
  const FiberParams p = makeParams(a);
  const Mat3 h = cellFromArgs(a["hSize"], a["cellSize"]);
  return std::make_shared<FiberNetwork>(PeriodicCell(h), toVec3List("pos", a["pos"]), offsetsFrom(a["fiberOffsets"]), p);
}

// (the constructor made by make_constructor, which a raw __init__ calls with (self, args, kwargs))
bp::object networkConstructor;
bp::object initNetwork(bp::tuple args, bp::dict kw) {
  return networkConstructor(bp::object(args[0]), bp::tuple(args.slice(1, bp::_)), kw);
}

bp::object makeRandom(bp::tuple args, bp::dict kw) {
  std::vector<CallArgs::Param> sig = modelParams({"nFibers", "alpha", "density", {"seed", bp::object(0)}});
  sig.emplace_back("overlap", bp::object(true));
  const CallArgs a("FiberNetwork.random", sig, args, kw);
  auto integer = [&a](const char* name, Index minimum) -> Index {
    const std::string allowed = "must be an integer >= " + std::to_string(minimum);
    const Index v = indexFrom(name, a[name], allowed);
    if (v < minimum) throwBadParameter(name, std::to_string(v), allowed);
    return v;
  };
  const Index nf = integer("nFibers", 1), al = integer("alpha", 2), s = integer("seed", 0);
  const Real rho = realFrom("density", a["density"]);
  const FiberParams p = makeParams(a);
  const bool overlap = boolFrom("overlap", a["overlap"]);
  return bp::object(randomNetwork(nf, al, rho, static_cast<std::uint64_t>(s), p, overlap));
}

bp::list sortFibers(FiberNetwork& n) {
  bp::list l;
  for (Index f : n.sortFibers()) l.append(f);
  return l;
}

// --- attributes ------------------------------------------------------------------------
np::ndarray getPos(bp::object self) {
  FiberNetwork& n = bp::extract<FiberNetwork&>(self);
  return viewN3(n.pos.data(), n.numNodes(), self);
}
void setPos(FiberNetwork& n, bp::object v) { assignN3("pos", v, n.pos); }
np::ndarray getVel(bp::object self) {
  FiberNetwork& n = bp::extract<FiberNetwork&>(self);
  return viewN3(n.vel.data(), n.numNodes(), self);
}
void setVel(FiberNetwork& n, bp::object v) { assignN3("vel", v, n.vel); }

np::ndarray getOffsets(const FiberNetwork& n) {
  const auto& o = n.fiberOffsets();
  np::ndarray a = np::empty(bp::make_tuple(o.size()), np::dtype::get_builtin<std::int64_t>());
  std::copy(o.begin(), o.end(), reinterpret_cast<std::int64_t*>(a.get_data()));
  return a;
}

bp::object getCellSize(const FiberNetwork& n) { return toPython(n.cell().size()); }
void setCellSize(FiberNetwork& n, bp::object s) { n.deformCell(cellSizeFrom(s), AffineMode::None); }
bp::object getHSize(const FiberNetwork& n) { return toPython(n.cell().hSize()); }
void setHSize(FiberNetwork& n, bp::object h) { n.deformCell(hSizeFrom(h), AffineMode::None); }

#define PARAM_ACCESSORS(NAME, CHECK)                          \
  double get##NAME(const FiberNetwork& n) { return n.params().NAME; } \
  void set##NAME(FiberNetwork& n, bp::object o) {              \
    const double v = realFrom(#NAME, o);                        \
    CHECK(#NAME, v);                                            \
    FiberParams p = n.params();                                 \
    p.NAME = v;                                                 \
    n.setParams(p);                                             \
  }
PARAM_ACCESSORS(D, requirePositive)
PARAM_ACCESSORS(KS, requireNonNegative)
PARAM_ACCESSORS(KB, requireNonNegative)
PARAM_ACCESSORS(KI, requireNonNegative)
PARAM_ACCESSORS(mass, requirePositive)
#undef PARAM_ACCESSORS

const char* const kModes = "must be 'fibers' (rigid fibers, centres affine), 'nodes' (every node affine) or 'none'";
AffineMode modeFrom(const std::string& m) {
  if (m == "fibers") return AffineMode::FiberCentres;
  if (m == "nodes") return AffineMode::Nodes;
  if (m == "none") return AffineMode::None;
  throwBadParameter("mode", "'" + m + "'", kModes);
}

// --- methods ---------------------------------------------------------------------------
// Every method that reads the state checks it first, once per call (requireValidState: a
// non-finite position or velocity, or a node beyond 2^20 cell images, is a ValueError naming
// the node), and a result that overflows at such a state (extreme stiffnesses or stretches)
// is a ValueError too, never an inf or NaN handed back.
FiberNetwork& valid(FiberNetwork& n) {
  n.requireValidState();
  return n;
}

[[noreturn]] void throwOverflow(const FiberNetwork& n, const std::string& what) {
  const FiberParams& p = n.params();
  throwBadParameter("state", "(finite and within bounds)",
                    what + " is not finite: it overflows double precision at these stiffnesses (KS = " +
                        formatReal(p.KS) + ", KB = " + formatReal(p.KB) + ", KI = " + formatReal(p.KI) +
                        ") and positions (bond stretches, overlaps) or velocities");
}
void requireFiniteResult(const FiberNetwork& n, const std::string& what, Real v) {
  if (!std::isfinite(v)) throwOverflow(n, what + " (" + formatReal(v) + ")");
}
void requireFiniteResult(const FiberNetwork& n, const std::string& what, const Mat3& m) {
  if (!m.allFinite()) throwOverflow(n, what);
}
void requireFiniteForces(const FiberNetwork& n) {
  for (Index i = 0; i < n.numNodes(); ++i)
    if (!n.force[i].allFinite()) throwOverflow(n, "the force on node " + std::to_string(i));
}

bp::dict energy(FiberNetwork& n) {
  Energies e;
  valid(n).computeForces(&e);
  requireFiniteResult(n, "the energy", e.total());
  bp::dict d;
  d["stretch"] = e.stretch;
  d["bend"] = e.bend;
  d["contact"] = e.contact;
  d["crosslink"] = e.crosslink;  // cross-link energy
  d["total"] = e.total();
  return d;
}

np::ndarray fiberEnergies(FiberNetwork& n) {
  std::vector<Energies> per;
  Energies e;
  valid(n).computeForces(&e, nullptr, &per);
  requireFiniteResult(n, "the energy", e.total());
  np::ndarray a = np::empty(bp::make_tuple(per.size(), 4), np::dtype::get_builtin<double>());  // (cross-link: 4th column)
  double* p = reinterpret_cast<double*>(a.get_data());
  for (std::size_t f = 0; f < per.size(); ++f) {
    p[4 * f] = per[f].stretch;
    p[4 * f + 1] = per[f].bend;
    p[4 * f + 2] = per[f].contact;
    p[4 * f + 3] = per[f].crosslink;
  }
  return a;
}

np::ndarray forces(FiberNetwork& n) {
  valid(n).computeForces();
  requireFiniteForces(n);
  return copyN3(n.force);
}

Mat3 checkedVirial(FiberNetwork& n) {
  Mat3 w;
  valid(n).computeForces(nullptr, &w);
  requireFiniteResult(n, "the virial", w);
  return w;
}
bp::object stress(FiberNetwork& n) { return toPython(Mat3(-checkedVirial(n) / n.cell().volume())); }
bp::object virial(FiberNetwork& n) { return toPython(checkedVirial(n)); }
Real pressure(FiberNetwork& n) { return checkedVirial(n).trace() / (3.0 * n.cell().volume()); }
Real kineticEnergy(FiberNetwork& n) {
  const Real e = valid(n).kineticEnergy();
  requireFiniteResult(n, "the kinetic energy", e);
  return e;
}
Real stretchStrain(FiberNetwork& n) { return maxStretchStrain(valid(n)); }
void updateNeighbors(FiberNetwork& n, bp::object force) { valid(n).updateNeighbors(boolFrom("force", force)); }

void deformCell(FiberNetwork& n, bp::object h, bp::object mode) {
  const Mat3 m = hSizeFrom(h);
  n.deformCell(m, modeFrom(strFrom("mode", mode, kModes)));
}
void scaleCell(FiberNetwork& n, bp::object factor, bp::object mode) {
  const Real f = realFrom("factor", factor);
  requirePositive("factor", f);
  n.deformCell(f * n.cell().hSize(), modeFrom(strFrom("mode", mode, kModes)));
}

bp::dict contacts(FiberNetwork& n, bp::object effectiveDiameter) {
  const double dEff =
      effectiveDiameter.is_none() ? 0.996 * n.params().D : realFrom("effectiveDiameter", effectiveDiameter);
  const ContactStats s = countContacts(valid(n), dEff);
  bp::dict d;
  d["numContacts"] = s.numContacts;
  d["numClosePairs"] = s.numClosePairs;
  d["perFiber"] = s.perFiber;
  bp::list counts;
  for (Index c : s.perFiberCounts) counts.append(c);
  d["perFiberCounts"] = counts;
  bp::list list;
  for (const Contact& c : s.contacts) list.append(bp::make_tuple(c.i, c.j, c.fiberI, c.fiberJ, c.numPairs));
  d["contacts"] = list;
  return d;
}

np::ndarray neighborPairs(FiberNetwork& n) {
  valid(n).updateNeighbors();
  const auto& off = n.neighbors().offsets();
  const auto& nb = n.neighbors().neighbors();
  std::vector<std::int64_t> flat;
  for (Index i = 0; i < n.numNodes(); ++i)
    for (std::uint64_t k = off[i]; k < off[i + 1]; ++k)
      if (static_cast<Index>(nb[k]) > i) {
        flat.push_back(i);
        flat.push_back(nb[k]);
      }
  np::ndarray a = np::empty(bp::make_tuple(flat.size() / 2, 2), np::dtype::get_builtin<std::int64_t>());
  std::copy(flat.begin(), flat.end(), reinterpret_cast<std::int64_t*>(a.get_data()));
  return a;
}

bp::object fiberCentre(const FiberNetwork& n, bp::object fiber) {
  const std::string allowed = "must be an integer in [0, " + std::to_string(n.numFibers()) + ")";
  const Index f = indexFrom("fiber", fiber, allowed);
  if (f < 0 || f >= n.numFibers()) throwBadParameter("fiber", std::to_string(f), allowed);
  n.requireValidState(n.fiberOffsets()[f], n.fiberOffsets()[f + 1]);  // (the nodes it reads)
  return toPython(n.fiberCentre(f));
}

Index fiberOf(const FiberNetwork& n, bp::object node) {
  const std::string allowed = "must be an integer in [0, " + std::to_string(n.numNodes()) + ")";
  const Index i = indexFrom("node", node, allowed);
  if (i < 0 || i >= n.numNodes()) throwBadParameter("node", std::to_string(i), allowed);
  return n.fiberOf(i);
}

NetPtr copyNetwork(const FiberNetwork& n) {
  n.requireValidState();
  auto c = std::make_shared<FiberNetwork>(n.cell(), n.pos, n.fiberOffsets(), n.params());
  c->vel = n.vel;
  c->setSkin(n.skin());
  c->setAdaptiveSkin(n.adaptiveSkin());
  c->setFixedNodes(n.fixedNodes());
  c->setExternalForces(n.externalForces());
  c->crossLinks = n.crossLinks;  // cross-link bonds and K_X
  return c;
}

bp::list getFixed(const FiberNetwork& n) {
  bp::list l;
  for (Index i : n.fixedNodes()) l.append(i);
  return l;
}
void setFixed(FiberNetwork& n, bp::object nodes) { n.setFixedNodes(offsetsFrom(nodes, "fixedNodes")); }
bp::list getExternal(const FiberNetwork& n) {
  bp::list l;
  for (const auto& [i, f] : n.externalForces()) l.append(bp::make_tuple(i, toPython(f)));
  return l;
}
void setExternal(FiberNetwork& n, bp::object items) {
  if (!isSequence(items)) throwBadType("externalForces", items, "must be a list of (node index, 3 numbers)");
  std::vector<std::pair<Index, Vec3>> v;
  const Py_ssize_t m = bp::len(items);
  for (Py_ssize_t k = 0; k < m; ++k) {
    bp::object it = items[k];
    if (!isSequence(it) || bp::len(it) != 2) throwBadParameter("externalForces", "with entry " + std::to_string(k), "entries must be (node, force vector)");
    bp::extract<Index> node(it[0]);
    bp::extract<Vec3> f(it[1]);
    if (!node.check() || !f.check())
      throwBadParameter("externalForces", "with entry " + std::to_string(k), "entries must be (node index, 3 numbers)");
    v.emplace_back(node(), f());
  }
  n.setExternalForces(std::move(v));
}

std::size_t memoryBytes(const FiberNetwork& n) {
  return 3 * n.pos.capacity() * sizeof(Vec3) + n.links().capacity() + n.fiberOffsets().capacity() * sizeof(Index) +
         n.neighbors().bytes() + n.forcePassState().bytes() + n.crossLinks.bytes();
}

}  // namespace

void exportNetwork() {
  using namespace boost::python;
  networkConstructor = make_constructor(&makeNetwork);
  // (the adaptive skin's limits from the constants that set them)
  std::ostringstream maxSkin;
  maxSkin << FiberNetwork::kMaxAdaptiveSkin;
  static const std::string skinDoc =
      "Verlet-list skin (length, >= 0; default 0.3 D). The list holds pairs closer than D + skin\n"
      "and is rebuilt when the two largest node displacements since the build add up to more\n"
      "than the skin, or the cell changed. With adaptiveSkin the skin in use (listSkin) widens\n"
      "up to " + maxSkin.str() + " D while the list goes stale within " + std::to_string(FiberNetwork::kFastRebuild) +
      " checks of its build and narrows back to\nthis value once it lasts more than " +
      std::to_string(FiberNetwork::kSlowRebuild) + ".";
  class_<FiberNetwork, NetPtr, boost::noncopyable>(
      "FiberNetwork",
      "A network of bead-chain fibers in a periodic cell (the scene object of yade-fiber).\n\n"
      "Potential energy (Rodney, Fivel & Dendievel, PRL 95, 108004 (2005), Eq. 1):\n"
      "  E = sum_(i,i+1) KS/2 (1 - r/D)^2 + sum_(i-1,i,i+1) KB/2 (theta - pi)^2\n"
      "    + sum_(i,j) non-consecutive KI/2 H(D - r) (1 - r/D)^(5/2)\n"
      "    + sum_(cross-links) KX/2 ((r - r0)/D)^2   (none unless made: see crossLink)\n"
      "D: bead diameter = rest spacing (length); KS, KB, KI: stiffnesses (energy); forces in K/D.\n"
      "Only consecutive pairs (i, i+1) of one fiber are excluded from the Hertz term.\n\n"
      "Fiber f owns nodes fiberOffsets[f] .. fiberOffsets[f+1]-1; positions are unwrapped\n"
      "(continuous along a fiber); non-bonded pairs use the minimum image.\n\n"
      "Usage: net = yadefiber.FiberNetwork.random(nFibers=400, alpha=20, density=0.1, seed=1)\n"
      "       net.energy()['total']; net.forces(); net.stress()\n"
      "Related: QuenchedVerletIntegrator, FireIntegrator, FiberIsoCompressor, yadefiber.yadeview.",
      no_init)
      .def("__init__", raw_function(&initNetwork, 1),
           "FiberNetwork(pos, fiberOffsets, hSize=None, cellSize=None, D=1, KS=1, KB=1, KI=1, mass=1)\n"
           "pos: (N, 3) node positions; fiberOffsets: [0, n_0, n_0+n_1, ..., N] (fibers may differ\n"
           "in length); exactly one of hSize (3x3, columns = cell vectors, like O.cell.hSize) or\n"
           "cellSize (3 edge lengths of an orthorhombic cell).")
      .def("random", raw_function(&makeRandom),
           "FiberNetwork.random(nFibers, alpha, density, seed=0, D=1, KS=1, KB=1, KI=1, mass=1, overlap=True)\n"
           "nFibers straight fibers of alpha nodes (spacing D), uniform random centres and isotropic\n"
           "directions, in a cube sized so that rho = pi D^3 (3 alpha - 1)/12 nFibers / V = density.\n"
           "overlap=False: random sequential addition, a fiber is redrawn while any node is closer\n"
           "than D to a placed node (free-fiber start, E = 0; ValueError if no place is found).\n"
           "The same seed gives the same network on every machine.")
      .staticmethod("random")
      .add_property("pos", &getPos, &setPos,
                    "Node positions, (N, 3) float64 numpy array viewing the network's memory (length).\n"
                    "Writable: edit in place or assign an (N, 3) array. Unwrapped coordinates, finite and\n"
                    "within 2^20 cell images of the origin cell (see checkState).")
      .add_property("vel", &getVel, &setVel, "Node velocities, (N, 3) numpy view (length/time); writable.")
      .add_property("fiberOffsets", &getOffsets,
                    "Fiber f owns nodes fiberOffsets[f] .. fiberOffsets[f+1]-1 (int64 numpy copy, N_F + 1 entries).")
      .add_property("numNodes", &FiberNetwork::numNodes, "Number of nodes N.")
      .add_property("numFibers", &FiberNetwork::numFibers, "Number of fibers N_F.")
      .add_property("cellSize", &getCellSize, &setCellSize,
                    "Lengths of the three cell vectors (Vector3; the edges of an orthorhombic cell).\n"
                    "Assigning sets an orthorhombic cell without moving nodes; use scaleCell/deformCell\n"
                    "for affine changes.")
      .add_property("hSize", &getHSize, &setHSize,
                    "Cell matrix (Matrix3), columns are the cell vectors as in YADE's O.cell.hSize.\n"
                    "Assigning does not move nodes.")
      .add_property("volume", +[](const FiberNetwork& n) { return n.cell().volume(); }, "Cell volume V.")
      .add_property("D", &getD, &setD, "Bead diameter = rest spacing of consecutive nodes (length, > 0; default 1).")
      .add_property("KS", &getKS, &setKS, "Stretch stiffness K_S (energy, >= 0; default 1).")
      .add_property("KB", &getKB, &setKB, "Bending stiffness K_B (energy, >= 0; default 1).")
      .add_property("KI", &getKI, &setKI, "Hertz interaction stiffness K_I (energy, >= 0; default 1).")
      .add_property("mass", &getmass, &setmass, "Mass of one node (> 0; default 1).")
      .add_property("skin", &FiberNetwork::skin, &FiberNetwork::setSkin, skinDoc.c_str())
      .add_property("adaptiveSkin", &FiberNetwork::adaptiveSkin, &FiberNetwork::setAdaptiveSkin,
                    "Adapt the list skin to how fast nodes move (default True; forces do not depend on it).")
      .add_property("listSkin", +[](const FiberNetwork& n) { return n.neighbors().skin(); },
                    "The skin of the current neighbour list (0 before the first build).")
      .add_property("numNeighborBuilds", +[](const FiberNetwork& n) { return n.neighbors().numBuilds(); },
                    "How many times the neighbour list was built.")
      .add_property("density", &FiberNetwork::density,
                    "Relative density rho = sum_f pi D^3 (3 n_f - 1)/12 / V (capped cylinders).")
      .add_property("fixedNodes", &getFixed, &setFixed,
                    "Indices of nodes held in place (clamps): zero force and velocity after every force\n"
                    "evaluation. Default [].")
      .add_property("externalForces", &getExternal, &setExternal,
                    "[(node, Vector3 force)]: constant loads added to the model forces (not to energy()\n"
                    "or the virial). Default [].")
      .def("energy", &energy, "energy() -> dict(stretch, bend, contact, crosslink, total) at the current positions\n"
           "(crosslink: the cross-links' KX/2 ((r - r0)/D)^2, 0 without them).")
      .def("fiberEnergies", &fiberEnergies, "fiberEnergies() -> (N_F, 4) numpy: stretch, bend, contact, crosslink energy of each\n"
           "fiber (a pair's contact energy is assigned to the fiber of its lower node index, half of a\n"
           "cross-link's to each of its two fibers).")
      .def("forces", &forces, "forces() -> (N, 3) numpy copy of -dE/dx at the current positions.")
      .def("stress", &stress,
           "stress() -> Matrix3 virial stress sigma = -(1/V) sum r (x) F (configurational part only),\n"
           "with YADE's sign convention: compression negative. pressure() = -trace(sigma)/3.")
      .def("virial", &virial, "virial() -> Matrix3 W = sum r (x) F over bonds, triples and pairs (energy units).")
      .def("pressure", &pressure,
           "pressure() -> P = trace(W)/(3V) = -dE/dV for affine deformation; positive in compression.")
      .def("kineticEnergy", &kineticEnergy, "kineticEnergy() -> 1/2 m sum |v|^2.")
      .def("scaleCell", &scaleCell, (arg("factor"), arg("mode") = "fibers"),
           "scaleCell(factor, mode='fibers'): multiply the cell matrix by factor. mode 'fibers' translates\n"
           "each fiber rigidly so that its centre of mass follows the affine map (the reference\n"
           "protocol), 'nodes' maps every node, 'none' moves nothing.")
      .def("deformCell", &deformCell, (arg("hSize"), arg("mode") = "fibers"),
           "deformCell(hSize, mode='fibers'): set a new cell matrix; nodes follow per mode (see scaleCell).")
      .def("contacts", &contacts, (arg("effectiveDiameter") = object()),
           "contacts(effectiveDiameter=0.996*D) -> dict with numContacts, numClosePairs, perFiber (z = 2C/N_F),\n"
           "perFiberCounts and contacts [(i, j, fiberI, fiberJ, numPairs)].\n"
           "Rule: non-consecutive node pairs closer than effectiveDiameter; two such pairs (i,j), (k,l)\n"
           "of the same two fibers with |i-k| <= 1 and |j-l| <= 1 are one contact (transitively).\n"
           "A fiber touching itself makes one contact counted twice for that fiber.")
      .def("maxStretchStrain", &stretchStrain, "maxStretchStrain() -> max |r/D - 1| over consecutive pairs.")
      .def("neighborPairs", &neighborPairs, "neighborPairs() -> (M, 2) int64 numpy of listed pairs i < j (within D + skin).")
      .def("updateNeighbors", &updateNeighbors, (arg("force") = false),
           "updateNeighbors(force=False): rebuild the Verlet list if stale (or always).")
      .def("fiberCentre", &fiberCentre, (arg("fiber")), "fiberCentre(fiber) -> Vector3 centre of mass (unwrapped).")
      .def("fiberOf", &fiberOf, (arg("node")), "fiberOf(node) -> index of the fiber owning node.")
      .def("sortFibers", &sortFibers,
           "sortFibers() -> order: renumber the fibers in Morton (Z-curve) order of their wrapped\n"
           "centres, so that fibers close in space are close in memory (faster force evaluation in\n"
           "large networks and better scaling over threads; FiberNetwork.random does it already).\n"
           "Nodes keep their order within a fiber; velocities, fixedNodes and externalForces follow\n"
           "their nodes; pos and vel views stay valid. New fiber f is old fiber order[f] (a list).")
      .def("checkState", +[](const FiberNetwork& n) { n.requireValidState(); },
           "checkState(): raise ValueError naming the first node whose position or velocity is not finite,\n"
           "or that lies beyond 2^20 = 1048576 cell images of the cell at the origin (fractional\n"
           "coordinates |s_k| <= 2^20, s = hSize^-1 x; beyond, unwrapped coordinates lose the precision\n"
           "of separations and bond lengths). Every method that reads the state (energy, forces,\n"
           "stress, virial, pressure, kineticEnergy, contacts, maxStretchStrain, neighborPairs,\n"
           "fiberCentre, scaleCell, deformCell, sortFibers, copy, the integrators' run) makes this\n"
           "check once per call, and refuses a result that overflows (ValueError), so that a state\n"
           "edited through the pos and vel views never gives NaN or inf silently.")
      .def("copy", &copyNetwork, "copy() -> an independent FiberNetwork with the same nodes, velocities, cell, parameters\n"
           "and cross-links.")
      .def("memoryBytes", &memoryBytes, "memoryBytes() -> bytes held by node arrays, topology, neighbour list and cross-links.");
}

}  // namespace py
}  // namespace yadefiber
