// yade-fiber Python bindings: relaxation engines.
#include "relax/FireIntegrator.hpp"
#include "relax/QuenchedVerletIntegrator.hpp"
#include "Converters.hpp"

#include <algorithm>
#include <type_traits>

namespace yadefiber {
namespace py {

namespace {

std::string normName(ResidualNorm n) { return n == ResidualNorm::Max ? "max" : "rms"; }
std::string quenchRuleName(QuenchedVerletIntegrator::QuenchRule r) {
  return r == QuenchedVerletIntegrator::QuenchRule::Node ? "node" : "component";
}
QuenchedVerletIntegrator::QuenchRule quenchRuleFrom(const std::string& s) {
  if (s == "node") return QuenchedVerletIntegrator::QuenchRule::Node;
  if (s == "component") return QuenchedVerletIntegrator::QuenchRule::Component;
  throwBadParameter("quenchRule", "'" + s + "'", "must be 'node' or 'component'");
}
ResidualNorm normFrom(const std::string& s) {
  if (s == "max") return ResidualNorm::Max;
  if (s == "rms") return ResidualNorm::Rms;
  throwBadParameter("residualNorm", "'" + s + "'", "must be 'max' or 'rms'");
}

/// An integer >= 0 from Python (int or numpy integer; not bool or float), else ValueError.
Index countFrom(const std::string& name, bp::object o) {
  Index v = -1;
  if (!PyBool_Check(o.ptr()) && PyIndex_Check(o.ptr())) {
    bp::object i(bp::handle<>(PyNumber_Index(o.ptr())));
    int overflow = 0;
    const long long x = PyLong_AsLongLongAndOverflow(i.ptr(), &overflow);
    if (!overflow) v = static_cast<Index>(x);
  }
  if (v < 0)
    throwBadParameter(name, bp::extract<std::string>(bp::str(o))() + " (of Python type " + Py_TYPE(o.ptr())->tp_name + ")",
                      "must be an integer >= 0");
  return v;
}

// A checked attribute: the setter validates before storing, so a bad value never reaches run().
// The allowed range is the integrator's (its parameter table, checkParameter).
#define CHECKED(CLASS, NAME)                                                  \
  double get_##CLASS##_##NAME(const CLASS& o) { return o.NAME; }             \
  void set_##CLASS##_##NAME(CLASS& o, bp::object obj) {                       \
    const double v = realFrom(#NAME, obj);                                    \
    CLASS::checkParameter(#NAME, v);                                          \
    o.NAME = v;                                                               \
  }
CHECKED(QuenchedVerletIntegrator, dtFactor)
CHECKED(QuenchedVerletIntegrator, dt)
CHECKED(QuenchedVerletIntegrator, tolerance)
CHECKED(FireIntegrator, dtFactor)
CHECKED(FireIntegrator, dt)
CHECKED(FireIntegrator, dtMaxRatio)
CHECKED(FireIntegrator, dtMinRatio)
CHECKED(FireIntegrator, dmax)
CHECKED(FireIntegrator, tolerance)
CHECKED(FireIntegrator, fInc)
CHECKED(FireIntegrator, fDec)
CHECKED(FireIntegrator, alphaStart)
CHECKED(FireIntegrator, fAlpha)
#undef CHECKED
/// What both integrators' run() doc strings say about interrupts and progress (a macro, so that
/// each doc string is one literal).
#define YADEFIBER_RUN_INTERRUPT_DOC \
    "Ctrl-C (SIGINT, any Python signal handler) stops a run within about 0.1 s plus a step,\n" \
    "at a completed step, and raises KeyboardInterrupt there: the network keeps that step's\n" \
    "positions and velocities, and a later run() continues as if uninterrupted (the same\n" \
    "bits). progress: None or a callable progress(steps, residual), called with the steps\n" \
    "taken in this call and the residual after them, at most once per progressEvery seconds\n" \
    "(>= 0; default 1.0), at a completed step; an exception it raises stops the run the same\n" \
    "way. Neither changes the trajectory."

// FireIntegrator.runState: a dict of plain numbers (JSON- and pickle-friendly), or None.
const char* const kRunStateKeys[] = {"numNodes", "dt", "alpha", "nPos", "steps", "lastDrift"};
bp::object getRunState(const FireIntegrator& o) {
  FireIntegrator::RunState s;
  if (!o.runState(s)) return bp::object();
  bp::dict d;
  d["numNodes"] = s.numNodes;
  d["dt"] = s.dt;
  d["alpha"] = s.alpha;
  d["nPos"] = s.nPos;
  d["steps"] = s.steps;
  d["lastDrift"] = s.lastDrift;
  return d;
}
void setRunState(FireIntegrator& o, bp::object v) {
  if (v.is_none()) return o.restart();
  bp::extract<bp::dict> isDict(v);
  if (!isDict.check()) throwBadType("runState", v, "must be None or a dict as read from runState");
  bp::dict d = isDict();
  std::string keys;
  for (const char* k : kRunStateKeys) keys += std::string(keys.empty() ? "" : ", ") + k;
  bp::list given = d.keys();
  for (Py_ssize_t k = 0; k < bp::len(given); ++k) {
    const std::string key = bp::extract<std::string>(bp::str(given[k]))();
    if (std::find(std::begin(kRunStateKeys), std::end(kRunStateKeys), key) == std::end(kRunStateKeys))
      throwBadParameter("runState", "with the key '" + key + "'", "its keys are " + keys);
  }
  for (const char* k : kRunStateKeys)
    if (!d.has_key(k)) throwBadParameter("runState", "without the key '" + std::string(k) + "'", "its keys are " + keys);
  auto count = [&d](const char* k) {
    const Index v = indexFrom(std::string("runState ") + k, d[k], "must be an integer >= 0");
    if (v < 0) throwBadParameter(std::string("runState ") + k, std::to_string(v), "must be an integer >= 0");
    return v;
  };
  FireIntegrator::RunState s;
  s.numNodes = count("numNodes");
  s.dt = realFrom("runState dt", d["dt"]);
  s.alpha = realFrom("runState alpha", d["alpha"]);
  s.nPos = count("nPos");
  s.steps = count("steps");
  s.lastDrift = realFrom("runState lastDrift", d["lastDrift"]);
  o.setRunState(s);
}

Index getNDelay(const FireIntegrator& o) { return o.nDelay; }
void setNDelay(FireIntegrator& o, bp::object v) { o.nDelay = countFrom("nDelay", v); }

// run(net, maxSteps, progress=None, progressEvery=1.0), with the GIL released during the run
// (other Python threads, e.g. YADE's GUI, keep running). Between chunks of steps (RunHooks,
// about every 0.1 s) the GIL is taken back for a moment: pending signals are handled
// (PyErr_CheckSignals: Ctrl-C raises KeyboardInterrupt, or whatever the handler raises) and
// the progress callback is called; an exception from either stops the run at a completed
// step and is raised once the run returned.
class ReleasedGil {
 public:
  ReleasedGil() : state_(PyEval_SaveThread()) {}
  ~ReleasedGil() {
    PyEval_RestoreThread(state_);
    if (type_) PyErr_Restore(type_, value_, trace_);  // (raised by the caller: error_already_set)
  }
  ReleasedGil(const ReleasedGil&) = delete;
  ReleasedGil& operator=(const ReleasedGil&) = delete;
  /// f() with the GIL held; a Python exception it leaves is kept, and true returned (stop).
  template <class F>
  bool withGil(F&& f) {
    PyEval_RestoreThread(state_);
    const bool failed = f() || PyErr_Occurred();
    if (PyErr_Occurred() && !type_) PyErr_Fetch(&type_, &value_, &trace_);
    PyErr_Clear();
    state_ = PyEval_SaveThread();
    return failed;
  }
  bool raised() const { return type_ != nullptr; }

 private:
  PyThreadState* state_;
  PyObject *type_ = nullptr, *value_ = nullptr, *trace_ = nullptr;
};

template <class T>
bp::object runRaw(bp::tuple args, bp::dict kw) {
  const CallArgs a(std::string(std::is_same_v<T, FireIntegrator> ? "FireIntegrator" : "QuenchedVerletIntegrator") + ".run",
                   {"net", "maxSteps", {"progress", bp::object()}, {"progressEvery", bp::object(1.0)}}, args, kw, 1);
  T& integ = bp::extract<T&>(args[0]);
  bp::extract<FiberNetwork&> isNet(a["net"]);
  if (!isNet.check()) throwBadType("net", a["net"], "must be a yadefiber.FiberNetwork");
  FiberNetwork& net = isNet();
  const Index steps = countFrom("maxSteps", a["maxSteps"]);
  const bp::object progress = a["progress"];
  if (!progress.is_none() && !PyCallable_Check(progress.ptr()))
    throwBadType("progress", progress, "must be None or a callable progress(steps, residual)");
  const Real every = realFrom("progressEvery", a["progressEvery"]);
  requireNonNegative("progressEvery", every);
  RelaxResult r;
  bool raised = false;
  {
    ReleasedGil gil;
    RunHooks hooks;
    hooks.stop = [&gil]() { return gil.withGil([]() { return PyErr_CheckSignals() < 0; }); };
    if (!progress.is_none()) {
      hooks.progressSeconds = every;
      hooks.progress = [&gil, &progress](Index done, Real residual) {
        return gil.withGil([&]() {
          PyObject* out = PyObject_CallFunction(progress.ptr(), "Ld", static_cast<long long>(done), residual);
          Py_XDECREF(out);
          return out == nullptr;
        });
      };
    }
    r = integ.run(net, steps, &hooks);
    raised = gil.raised();
  }  // (the GIL back, the kept exception restored)
  if (raised) throw bp::error_already_set();
  return bp::object(r);
}

}  // namespace

void exportIntegrators() {
  using namespace boost::python;
  class_<RelaxResult>("RelaxResult", "Outcome of an integrator's run().", no_init)
      .def_readonly("steps", &RelaxResult::steps, "Time steps taken in this call.")
      .def_readonly("residual", &RelaxResult::residual, "Force residual at the end (max or rms |F| times D/K_B).")
      .def_readonly("converged", &RelaxResult::converged, "True when residual <= tolerance was reached.")
      .def_readonly("interrupted", &RelaxResult::interrupted,
                    "False from Python: a run stopped early (at a completed step) by Ctrl-C or by an exception\n"
                    "from its progress callback raises that exception instead of returning a RelaxResult.")
      .def_readonly("wallTime", &RelaxResult::wallTime, "Wall time of the call, seconds.")
      .def_readonly("scratchBytes", &RelaxResult::scratchBytes,
                    "The most bytes of scratch the call held at once, on top of the network's memoryBytes(): "
                    "a second position buffer (fixed-budget quenched Verlet, one thread), block sums, the "
                    "one scratch block that the threads' private position copies (split runs) and the "
                    "neighbour-list builds' binned positions borrow in turn (kept for the call, freed at its "
                    "end), and the larger of the two's other scratch (ghost tables; bins, a thread's part of "
                    "the list).")
      .def("__repr__", +[](const RelaxResult& r) {
        return "RelaxResult(steps=" + std::to_string(r.steps) + ", residual=" + formatReal(r.residual) +
               ", converged=" + (r.converged ? "True" : "False") + ", wallTime=" + formatReal(r.wallTime) + ")";
      });

  class_<QuenchedVerletIntegrator>(
      "QuenchedVerletIntegrator",
      "The reference static relaxation (Rodney et al. 2005): velocity Verlet in which each node's\n"
      "velocity is zeroed whenever F_i . v_i < 0.\n"
      "  v += dt/(2m) F; x += dt v; F = F(x); v += dt/(2m) F; v_i = 0 if F_i.v_i < 0\n"
      "Time step dt = sqrt(dtFactor m D^2 / K_eff), K_eff = max(KB, KS/4, KI/4), i.e. the reference\n"
      "KB dt^2/(m D^2) = 0.16 when KS = KB = KI. quench=False gives plain velocity Verlet.\n"
      "Usage: QuenchedVerletIntegrator(tolerance=1e-6).run(net, 2000000)\n"
      "Stops when the residual (max |F_i| D/K_B) <= tolerance (if > 0) or after maxSteps.\n"
      "Raises InstabilityError (network left at the last good step) on a non-finite force or a node\n"
      "that would move more than D/2 in one step. Related: FireIntegrator.")
      .add_property("dtFactor", &get_QuenchedVerletIntegrator_dtFactor, &set_QuenchedVerletIntegrator_dtFactor,
                    "c in dt = sqrt(c m D^2/K_eff) (> 0; default 0.16, the reference value).")
      .add_property("dt", &get_QuenchedVerletIntegrator_dt, &set_QuenchedVerletIntegrator_dt,
                    "Explicit time step (time, >= 0); 0 (default) = derived from dtFactor.")
      .def_readwrite("quench", &QuenchedVerletIntegrator::quench,
                     "Zero a node's velocity when F.v < 0 (default True); False = plain velocity Verlet.")
      .add_property("quenchRule", +[](const QuenchedVerletIntegrator& o) { return quenchRuleName(o.quenchRule); },
                    +[](QuenchedVerletIntegrator& o, const std::string& s) { o.quenchRule = quenchRuleFrom(s); },
                    "What the quench zeroes: 'node' (default, the reference's rule): v_i = 0 where F_i . v_i < 0;\n"
                    "'component': each component v_ic = 0 where F_ic v_ic < 0, x, y and z on their own.")
      .def_readwrite("splitSteps", &QuenchedVerletIntegrator::splitSteps,
                     "With a fixed budget (tolerance 0) on several threads, run the steps between neighbour-list\n"
                     "checks in one parallel region, each thread on its own nodes with private position copies\n"
                     "(default True). The trajectory is the same bits either way; False is slower on 2+ threads.")
      .add_property("tolerance", &get_QuenchedVerletIntegrator_tolerance, &set_QuenchedVerletIntegrator_tolerance,
                    "Stop when residual <= tolerance (dimensionless, >= 0); 0 (default) runs the whole budget\n"
                    "as the reference's fixed 2e6 steps per increment.")
      .add_property("residualNorm", +[](const QuenchedVerletIntegrator& o) { return normName(o.residualNorm); },
                    +[](QuenchedVerletIntegrator& o, const std::string& s) { o.residualNorm = normFrom(s); },
                    "'max' (default) or 'rms' norm of the nodal forces for the residual.")
      .def("timeStep", &QuenchedVerletIntegrator::timeStep, (arg("net")), "timeStep(net) -> the dt used for this network.")
      .def("run", raw_function(&runRaw<QuenchedVerletIntegrator>, 1),
           "run(net, maxSteps, progress=None, progressEvery=1.0) -> RelaxResult. Velocities carry over between calls.\n"
           YADEFIBER_RUN_INTERRUPT_DOC);

  class_<FireIntegrator>(
      "FireIntegrator",
      "FIRE minimiser (Bitzek et al., PRL 97, 170201 (2006)) with the FIRE 2.0 refinements of\n"
      "Guenole et al., Comput. Mater. Sci. 175, 109584 (2020): semi-implicit Euler, mixing\n"
      "v = (1-a) v + a |v| F/|F| after the velocity update, half-step back-off and v = 0 when\n"
      "P = F.v <= 0, dt *= fDec and a = alphaStart then (not during the first nDelay steps),\n"
      "dt = min(fInc dt, dtMax) and a *= fAlpha after nDelay steps with P > 0; steps capped at\n"
      "dmax D. Usage: FireIntegrator(tolerance=1e-5).run(net, 100000). Related:\n"
      "QuenchedVerletIntegrator.")
      .add_property("dtFactor", &get_FireIntegrator_dtFactor, &set_FireIntegrator_dtFactor,
                    "Initial dt0 = sqrt(dtFactor m D^2/K_eff) (> 0; default 0.16).")
      .add_property("dt", &get_FireIntegrator_dt, &set_FireIntegrator_dt, "Explicit initial time step (>= 0); 0 = from dtFactor.")
      .add_property("dtMaxRatio", &get_FireIntegrator_dtMaxRatio, &set_FireIntegrator_dtMaxRatio,
                    "dt_max / dt0 (> 0; default 1.0: dt0 is already 80 % of the stability limit of the bending\n"
                    "stencil, larger values make FIRE oscillate and back off).")
      .add_property("dtMinRatio", &get_FireIntegrator_dtMinRatio, &set_FireIntegrator_dtMinRatio,
                    "dt_min / dt0 (> 0; default 0.02).")
      .add_property("nDelay", &getNDelay, &setNDelay, "N_delay (default 5; tuned, see FireIntegrator.hpp).")
      .add_property("fInc", &get_FireIntegrator_fInc, &set_FireIntegrator_fInc, "dt growth factor (default 1.1).")
      .add_property("fDec", &get_FireIntegrator_fDec, &set_FireIntegrator_fDec, "dt reduction factor (default 0.5).")
      .add_property("alphaStart", &get_FireIntegrator_alphaStart, &set_FireIntegrator_alphaStart,
                    "initial mixing alpha (default 0.1; tuned, see FireIntegrator.hpp).")
      .add_property("fAlpha", &get_FireIntegrator_fAlpha, &set_FireIntegrator_fAlpha, "alpha decay factor (default 0.99).")
      .def_readwrite("initialDelay", &FireIntegrator::initialDelay, "No dt reduction in the first nDelay steps (default True).")
      .add_property("dmax", &get_FireIntegrator_dmax, &set_FireIntegrator_dmax,
                    "Largest node displacement per step, in units of D (> 0; default 0.1).")
      .def_readwrite("splitSteps", &FireIntegrator::splitSteps,
                     "On several threads, run the steps between neighbour-list rebuilds in one parallel region,\n"
                     "each thread on its own nodes with private position copies (default True). The minimisation\n"
                     "is the same bits either way; False is slower on 2+ threads.")
      .add_property("tolerance", &get_FireIntegrator_tolerance, &set_FireIntegrator_tolerance,
                    "Stop when residual (max |F_i| D/K_B) <= tolerance (> 0; default 1e-4).")
      .add_property("residualNorm", +[](const FireIntegrator& o) { return normName(o.residualNorm); },
                    +[](FireIntegrator& o, const std::string& s) { o.residualNorm = normFrom(s); },
                    "'max' (default) or 'rms'.")
      .def("timeStep", &FireIntegrator::initialTimeStep, (arg("net")), "timeStep(net) -> initial dt0 for this network.")
      .def("run", raw_function(&runRaw<FireIntegrator>, 1),
           "run(net, maxSteps, progress=None, progressEvery=1.0) -> RelaxResult. The FIRE state (dt, alpha, counters) carries over from the\n"
           "previous call on the same network, so repeated short calls continue one minimisation.\n"
           YADEFIBER_RUN_INTERRUPT_DOC)
      .add_property("runState", &getRunState, &setRunState,
                    "The running state that run() carries from one call to the next, with the network's\n"
                    "positions and velocities all that a continued minimisation depends on: None when fresh\n"
                    "(never run, or after restart()), else a dict of numNodes (of its network), dt (the\n"
                    "current time step), alpha (the current mixing factor), nPos (steps with P > 0 in a\n"
                    "row), steps (since the start; the initial delay counts them) and lastDrift (time step\n"
                    "of the last drift, capped by dmax). Assigning a dict read from another integrator\n"
                    "makes the next run() continue that minimisation bit for bit, on the network given\n"
                    "(which must have numNodes nodes: a copy or a restored save of the one it ran on);\n"
                    "assigning None restarts. Saved by yadefiber.state with the settings.")
      .def("restart", &FireIntegrator::restart,
           "restart(): forget the FIRE state; the next run() starts with dt0, alphaStart and the initial delay.");
}

}  // namespace py
}  // namespace yadefiber
