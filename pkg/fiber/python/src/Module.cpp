// yade-fiber Python module _yadefiber (wrapped by the yadefiber package).
#include "core/Types.hpp"
#include "Converters.hpp"

#include <omp.h>

namespace yadefiber {
namespace py {
void exportNetwork();
void exportIntegrators();
void exportCrossLinks();  // cross-link methods and properties of FiberNetwork
}  // namespace py
}  // namespace yadefiber

namespace {

PyObject* instabilityErrorType = nullptr;

void translateInstability(const yadefiber::InstabilityError& e) {
  boost::python::object exc(boost::python::handle<>(boost::python::borrowed(instabilityErrorType)));
  boost::python::object inst = exc(e.what());
  inst.attr("step") = e.step();
  inst.attr("node") = e.node();
  PyErr_SetObject(instabilityErrorType, inst.ptr());
}

void setNumThreads(int n) {
  if (n < 1) yadefiber::throwBadParameter("numThreads", std::to_string(n), "must be an integer >= 1");
  omp_set_num_threads(n);
}

}  // namespace

BOOST_PYTHON_MODULE(_yadefiber) {
  using namespace boost::python;
  namespace np = boost::python::numpy;
  Py_Initialize();
  np::initialize();
  docstring_options doc(true, true, false);
  yadefiber::py::registerConverters();

  instabilityErrorType = PyErr_NewExceptionWithDoc(
      "yadefiber.InstabilityError",
      "A relaxation or dynamics run became numerically unstable; attributes step and node\n"
      "say where. The network keeps the last good state.",
      PyExc_RuntimeError, nullptr);
  scope().attr("InstabilityError") = object(handle<>(borrowed(instabilityErrorType)));
  register_exception_translator<yadefiber::InstabilityError>(&translateInstability);

  def("setNumThreads", &setNumThreads, (arg("n")), "setNumThreads(n): OpenMP threads for the fiber engines (also set by yade -jN).");
  def("numThreads", +[]() { return omp_get_max_threads(); }, "numThreads() -> OpenMP threads the engines use.");

  yadefiber::py::exportNetwork();
  yadefiber::py::exportCrossLinks();  // cross-link (after exportNetwork: adds to its class)
  yadefiber::py::exportIntegrators();
}
