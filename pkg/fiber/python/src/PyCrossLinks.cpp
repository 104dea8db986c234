// yade-fiber Python bindings: the cross-links of a FiberNetwork (core/CrossLinks.hpp), added
// to the FiberNetwork class that exportNetwork registered (methods and properties with their
// doc strings, as help(FiberNetwork) shows them).
#include "core/CrossLinks.hpp"
#include "core/FiberNetwork.hpp"
#include "Converters.hpp"

#include <cmath>
#include <string>

namespace yadefiber {
namespace py {

namespace {

const char* const kSeedAllowed = "must be an integer >= 0 (the random choice's seed)";

// crossLink(fraction=1.0, KX=None, seed=0, effectiveDiameter=None, selfContacts=True)
bp::object crossLink(bp::tuple args, bp::dict kw) {
  const CallArgs a("FiberNetwork.crossLink",
                   {{"fraction", bp::object(1.0)},
                    {"KX", bp::object()},
                    {"seed", bp::object(0)},
                    {"effectiveDiameter", bp::object()},
                    {"selfContacts", bp::object(true)}},
                   args, kw, 1);
  FiberNetwork& n = bp::extract<FiberNetwork&>(args[0]);
  n.requireValidState();
  const Real fraction = realFrom("fraction", a["fraction"]);
  if (!(std::isfinite(fraction) && fraction >= 0 && fraction <= 1))
    throwBadParameter("fraction", formatReal(fraction), "must be in [0, 1] (the share of the contacts bonded)");
  Real KX = n.crossLinks.KX();
  if (!a["KX"].is_none()) {
    KX = realFrom("KX", a["KX"]);
    requireNonNegative("KX", KX);
  }
  const Index seed = indexFrom("seed", a["seed"], kSeedAllowed);
  if (seed < 0) throwBadParameter("seed", std::to_string(seed), kSeedAllowed);
  const Real dEff = a["effectiveDiameter"].is_none() ? 0.996 * n.params().D
                                                     : realFrom("effectiveDiameter", a["effectiveDiameter"]);
  const bool self = boolFrom("selfContacts", a["selfContacts"]);
  // (every parameter checked before anything changes)
  const Index made = crossLinkContacts(n, fraction, static_cast<std::uint64_t>(seed), dEff, self);
  n.crossLinks.setKX(KX);
  return bp::object(made);
}

np::ndarray getPairs(const FiberNetwork& n) {
  const auto& b = n.crossLinks.bonds();
  np::ndarray a = np::empty(bp::make_tuple(b.size(), 2), np::dtype::get_builtin<std::int64_t>());
  auto* p = reinterpret_cast<std::int64_t*>(a.get_data());
  for (std::size_t k = 0; k < b.size(); ++k) {
    p[2 * k] = b[k].i;
    p[2 * k + 1] = b[k].j;
  }
  return a;
}

np::ndarray getRestLengths(const FiberNetwork& n) {
  const auto& b = n.crossLinks.bonds();
  np::ndarray a = np::empty(bp::make_tuple(b.size()), np::dtype::get_builtin<double>());
  auto* p = reinterpret_cast<double*>(a.get_data());
  for (std::size_t k = 0; k < b.size(); ++k) p[k] = b[k].r0;
  return a;
}

np::ndarray lengths(FiberNetwork& n) {
  n.requireValidState();
  const auto& b = n.crossLinks.bonds();
  np::ndarray a = np::empty(bp::make_tuple(b.size()), np::dtype::get_builtin<double>());
  auto* p = reinterpret_cast<double*>(a.get_data());
  for (std::size_t k = 0; k < b.size(); ++k) p[k] = n.cell().minImage(n.pos[b[k].j] - n.pos[b[k].i]).norm();
  return a;
}

// setCrossLinks(pairs, restLengths=None)
bp::object setCrossLinks(bp::tuple args, bp::dict kw) {
  const CallArgs a("FiberNetwork.setCrossLinks", {"pairs", {"restLengths", bp::object()}}, args, kw, 1);
  FiberNetwork& n = bp::extract<FiberNetwork&>(args[0]);
  bp::object pairs = a["pairs"], rest = a["restLengths"];
  const std::string pairAllowed = "must be a sequence of node index pairs (i, j), i < j in [0, " +
                                  std::to_string(n.numNodes()) + ") (e.g. an (M, 2) integer array)";
  if (!PySequence_Check(pairs.ptr()) || PyUnicode_Check(pairs.ptr())) throwBadType("pairs", pairs, pairAllowed);
  const Py_ssize_t m = bp::len(pairs);
  if (!rest.is_none() && (!PySequence_Check(rest.ptr()) || PyUnicode_Check(rest.ptr()) || bp::len(rest) != m))
    throwBadParameter("restLengths", "of Python type " + pyTypeName(rest),
                      "must be None (the current distances) or a sequence of " + std::to_string(m) +
                          " lengths (one per pair)");
  if (rest.is_none()) n.requireValidState();
  std::vector<CrossLink> bonds;
  bonds.reserve(m);
  for (Py_ssize_t k = 0; k < m; ++k) {
    bp::object it = pairs[k];
    const std::string name = "pairs[" + std::to_string(k) + "]";
    if (!PySequence_Check(it.ptr()) || PyUnicode_Check(it.ptr()) || bp::len(it) != 2)
      throwBadParameter(name, "of Python type " + pyTypeName(it), pairAllowed);
    CrossLink b;
    b.i = indexFrom(name, it[0], pairAllowed);
    b.j = indexFrom(name, it[1], pairAllowed);
    if (b.i < 0 || b.j < 0 || b.i >= n.numNodes() || b.j >= n.numNodes())
      throwBadParameter(name, "(" + std::to_string(b.i) + ", " + std::to_string(b.j) + ")", pairAllowed);
    b.r0 = rest.is_none() ? n.cell().minImage(n.pos[b.j] - n.pos[b.i]).norm()
                          : realFrom("restLengths[" + std::to_string(k) + "]", rest[k]);
    bonds.push_back(b);
  }
  n.crossLinks.assign(std::move(bonds), n.numNodes());  // (validates i < j, r0, duplicates)
  return bp::object();
}

Real getKX(const FiberNetwork& n) { return n.crossLinks.KX(); }
void setKX(FiberNetwork& n, bp::object o) { n.crossLinks.setKX(realFrom("KX", o)); }

}  // namespace

void exportCrossLinks() {
  bp::object cls = bp::scope().attr("FiberNetwork");
  bp::object property = bp::import("builtins").attr("property");
  auto addProperty = [&](const char* name, bp::object get, bp::object set, const char* doc) {
    bp::setattr(cls, name, property(get, set, bp::object(), doc));
  };
  bp::objects::add_to_namespace(
      cls, "crossLink", bp::raw_function(&crossLink, 1),
      "crossLink(fraction=1.0, KX=None, seed=0, effectiveDiameter=None, selfContacts=True) -> number of\n"
      "bonds made. Turn contacts of the current state into permanent cross-links: each a linear\n"
      "spring between two nodes with the rest length r0 = their distance now,\n"
      "  E = KX/2 ((r - r0)/D)^2   (r the minimum-image distance; the stretch law's form\n"
      "                              KS/2 (1 - r/D)^2: energy in units of KX, lengths in D),\n"
      "so F = KX (r - r0)/D^2 along the bond, and a bond held by a force F is extended by F D^2/KX.\n"
      "Contacts are those of contacts(effectiveDiameter) (default 0.996 D): one per fiber-fiber\n"
      "contact however many close node pairs make it, each bonded at its closest node pair.\n"
      "fraction (in [0, 1]): round(fraction C) of the C contacts, drawn uniformly without\n"
      "replacement with the seed (integer >= 0; the same choice on every machine); 1 bonds all of\n"
      "them. selfContacts: also bond a fiber to itself where it touches itself (a fold; they count\n"
      "in C when True). KX (energy, finite, >= 0): sets the one stiffness of all bonds (net.KX);\n"
      "None keeps it. Calling again adds bonds (a contact already bonded is skipped).\n"
      "Bonds enter energy() ('crosslink'), forces(), stress(), the integrators, yadefiber.state\n"
      "checkpoints and the LAMMPS export; they follow sortFibers() and copy(). A cross-linked\n"
      "network runs its steps on the shared node arrays (no split runs: a bond's partner may be\n"
      "any node). Bonds must stay shorter than half the cell's smallest width (minimum image).\n"
      "Usage: net.crossLink(fraction=0.5, KX=10, seed=1); net.energy()['crosslink']");
  addProperty("crossLinks", bp::make_function(&getPairs), bp::object(),
              "Cross-linked node pairs, (M, 2) int64 numpy copy, i < j per row, in bond order (the order of\n"
              "crossLinkRestLengths). Set them with setCrossLinks, make them with crossLink. Default: none.");
  addProperty("crossLinkRestLengths", bp::make_function(&getRestLengths), bp::object(),
              "Rest lengths r0 of the cross-links (length; (M,) float64 numpy copy): the distance of the\n"
              "two nodes when the bond was made.");
  addProperty("numCrossLinks", bp::make_function(+[](const FiberNetwork& n) { return n.crossLinks.size(); }),
              bp::object(), "Number of cross-links M (0 by default).");
  addProperty("KX", bp::make_function(&getKX), bp::make_function(&setKX),
              "Cross-link stiffness K_X (energy, finite, >= 0; default 1), the same for every bond:\n"
              "E = KX/2 ((r - r0)/D)^2 per bond. Kept when the bonds are cleared.");
  bp::objects::add_to_namespace(cls, "crossLinkLengths", bp::make_function(&lengths),
                                "crossLinkLengths() -> (M,) float64 numpy: the cross-links' current lengths r\n"
                                "(minimum image), in bond order.");
  bp::objects::add_to_namespace(
      cls, "setCrossLinks", bp::raw_function(&setCrossLinks, 1),
      "setCrossLinks(pairs, restLengths=None): replace the cross-links by the node pairs (i, j), i < j\n"
      "(an (M, 2) integer array or a list of pairs), with the given rest lengths (length, finite,\n"
      ">= 0) or, None, the pairs' current distances. A pair may be bonded once. The checkpoint\n"
      "restore of yadefiber.state uses it; crossLink makes bonds from contacts.");
  bp::objects::add_to_namespace(cls, "clearCrossLinks",
                                bp::make_function(+[](FiberNetwork& n) { n.crossLinks.clear(); }),
                                "clearCrossLinks(): remove every cross-link (KX is kept).");
}

}  // namespace py
}  // namespace yadefiber
