#include "Converters.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace yadefiber {
namespace py {

namespace {

bool isSequenceOf(PyObject* o, Py_ssize_t n) {
  if (!PySequence_Check(o) || PyUnicode_Check(o) || PyBytes_Check(o)) return false;
  return PySequence_Size(o) == n;
}

bool itemIsNumber(PyObject* seq, Py_ssize_t i) {
  PyObject* it = PySequence_GetItem(seq, i);
  if (!it) {
    PyErr_Clear();
    return false;
  }
  const bool ok = PyNumber_Check(it) && !PyUnicode_Check(it);
  Py_DECREF(it);
  return ok;
}

double itemAsDouble(PyObject* seq, Py_ssize_t i) {
  PyObject* it = PySequence_GetItem(seq, i);
  const double d = PyFloat_AsDouble(it);
  Py_XDECREF(it);
  return d;
}

struct Vec3FromSequence {
  static void* convertible(PyObject* o) {
    if (!isSequenceOf(o, 3)) return nullptr;
    for (Py_ssize_t i = 0; i < 3; ++i)
      if (!itemIsNumber(o, i)) return nullptr;
    return o;
  }
  static void construct(PyObject* o, bp::converter::rvalue_from_python_stage1_data* data) {
    void* storage = reinterpret_cast<bp::converter::rvalue_from_python_storage<Vec3>*>(data)->storage.bytes;
    Vec3* v = new (storage) Vec3;
    for (Py_ssize_t i = 0; i < 3; ++i) (*v)[i] = itemAsDouble(o, i);
    data->convertible = storage;
  }
};

struct Mat3FromSequence {
  static void* convertible(PyObject* o) {
    if (!isSequenceOf(o, 3)) return nullptr;
    for (Py_ssize_t i = 0; i < 3; ++i) {
      PyObject* row = PySequence_GetItem(o, i);
      if (!row) {
        PyErr_Clear();
        return nullptr;
      }
      bool ok = isSequenceOf(row, 3);
      for (Py_ssize_t j = 0; ok && j < 3; ++j) ok = itemIsNumber(row, j);
      Py_DECREF(row);
      if (!ok) return nullptr;
    }
    return o;
  }
  static void construct(PyObject* o, bp::converter::rvalue_from_python_stage1_data* data) {
    void* storage = reinterpret_cast<bp::converter::rvalue_from_python_storage<Mat3>*>(data)->storage.bytes;
    Mat3* m = new (storage) Mat3;
    for (Py_ssize_t i = 0; i < 3; ++i) {
      PyObject* row = PySequence_GetItem(o, i);
      for (Py_ssize_t j = 0; j < 3; ++j) (*m)(i, j) = itemAsDouble(row, j);
      Py_XDECREF(row);
    }
    data->convertible = storage;
  }
};

bool hasToPython(bp::type_info t) {
  const bp::converter::registration* r = bp::converter::registry::query(t);
  return r && r->m_to_python;
}

}  // namespace

void registerConverters() {
  bp::converter::registry::push_back(&Vec3FromSequence::convertible, &Vec3FromSequence::construct,
                                     bp::type_id<Vec3>());
  bp::converter::registry::push_back(&Mat3FromSequence::convertible, &Mat3FromSequence::construct,
                                     bp::type_id<Mat3>());
}

bp::object toPython(const Vec3& v) {
  if (hasToPython(bp::type_id<Vec3>())) return bp::object(v);
  np::ndarray a = np::empty(bp::make_tuple(3), np::dtype::get_builtin<double>());
  std::memcpy(a.get_data(), v.data(), 3 * sizeof(double));
  return a;
}

bp::object toPython(const Mat3& m) {
  if (hasToPython(bp::type_id<Mat3>())) return bp::object(m);
  np::ndarray a = np::empty(bp::make_tuple(3, 3), np::dtype::get_builtin<double>());
  double* p = reinterpret_cast<double*>(a.get_data());
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) p[3 * i + j] = m(i, j);
  return a;
}

np::ndarray viewN3(Vec3* data, Index n, bp::object owner) {
  return np::from_data(reinterpret_cast<double*>(data), np::dtype::get_builtin<double>(), bp::make_tuple(n, 3),
                       bp::make_tuple(3 * sizeof(double), sizeof(double)), owner);
}

np::ndarray copyN3(const std::vector<Vec3>& data) {
  const Index n = static_cast<Index>(data.size());
  np::ndarray a = np::empty(bp::make_tuple(n, 3), np::dtype::get_builtin<double>());
  if (n) std::memcpy(a.get_data(), data.data(), n * 3 * sizeof(double));
  return a;
}

namespace {
np::ndarray asFloatArray(const std::string& name, bp::object src) {
  bp::object numpy = bp::import("numpy");
  bp::object arr;
  try {
    arr = numpy.attr("ascontiguousarray")(src, "float64");
  } catch (const bp::error_already_set&) {
    PyErr_Clear();
    throwBadParameter(name, "of Python type " + std::string(Py_TYPE(src.ptr())->tp_name),
                      "must be an array-like of numbers with shape (n, 3)");
  }
  return bp::extract<np::ndarray>(arr);
}
}  // namespace

std::vector<Vec3> toVec3List(const std::string& name, bp::object src) {
  np::ndarray a = asFloatArray(name, src);
  if (a.get_nd() != 2 || a.shape(1) != 3) {
    std::string shape = "(";
    for (int k = 0; k < a.get_nd(); ++k) shape += (k ? ", " : "") + std::to_string(a.shape(k));
    shape += a.get_nd() == 1 ? ",)" : ")";
    throwBadParameter(name, "of shape " + shape, "must have shape (n, 3)");
  }
  const Index n = a.shape(0);
  std::vector<Vec3> out(n);
  const double* p = reinterpret_cast<const double*>(a.get_data());
  for (Index i = 0; i < n; ++i) {
    out[i] = Vec3(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
    if (!out[i].allFinite())
      throwBadParameter(name, "with a non-finite row " + std::to_string(i), "all values must be finite");
  }
  return out;
}

void assignN3(const std::string& name, bp::object src, std::vector<Vec3>& dst) {
  std::vector<Vec3> v = toVec3List(name, src);
  if (v.size() != dst.size())
    throwBadParameter(name, "of shape (" + std::to_string(v.size()) + ", 3)",
                      "must have shape (" + std::to_string(dst.size()) + ", 3), one row per node");
  std::copy(v.begin(), v.end(), dst.begin());  // in place: numpy views stay valid
}

std::string pyTypeName(bp::object o) { return Py_TYPE(o.ptr())->tp_name; }

void throwBadType(const std::string& name, bp::object o, const std::string& allowed) {
  PyErr_SetString(PyExc_TypeError, ("invalid " + name + " of Python type " + pyTypeName(o) + ": " + allowed).c_str());
  throw bp::error_already_set();
}

double realFrom(const std::string& name, bp::object o) {
  if (PyBool_Check(o.ptr()) || PyUnicode_Check(o.ptr()) || !PyNumber_Check(o.ptr())) throwBadType(name, o, "must be a number");
  bp::extract<double> e(o);
  if (!e.check()) throwBadType(name, o, "must be a number");
  return e();
}

Index indexFrom(const std::string& name, bp::object o, const std::string& allowed) {
  if (PyBool_Check(o.ptr()) || !PyIndex_Check(o.ptr())) {
    const std::string v = bp::extract<std::string>(bp::str(o))();
    throwBadParameter(name, v + " (of Python type " + pyTypeName(o) + ")", allowed);
  }
  bp::object i(bp::handle<>(PyNumber_Index(o.ptr())));
  int overflow = 0;
  const long long x = PyLong_AsLongLongAndOverflow(i.ptr(), &overflow);
  if (overflow) throwBadParameter(name, bp::extract<std::string>(bp::str(o))(), allowed + " (and fit in 64 bits)");
  return static_cast<Index>(x);
}

bool boolFrom(const std::string& name, bp::object o) {
  if (PyBool_Check(o.ptr())) return o.ptr() == Py_True;
  if (pyTypeName(o) == "numpy.bool_" || pyTypeName(o) == "numpy.bool") return PyObject_IsTrue(o.ptr()) == 1;
  throwBadType(name, o, "must be True or False");
}

std::string strFrom(const std::string& name, bp::object o, const std::string& allowed) {
  if (!PyUnicode_Check(o.ptr())) throwBadType(name, o, allowed);
  return bp::extract<std::string>(o)();
}

CallArgs::CallArgs(const std::string& func, std::vector<Param> sig, bp::tuple args, bp::dict kw, int skip)
    : func_(func), sig_(std::move(sig)), values_(sig_.size()) {
  auto fail = [this](const std::string& what) {
    PyErr_SetString(PyExc_TypeError, (func_ + "() " + what + "; its signature is " + signature()).c_str());
    throw bp::error_already_set();
  };
  const Py_ssize_t given = bp::len(args) - skip;
  if (given > static_cast<Py_ssize_t>(sig_.size()))
    fail("takes at most " + std::to_string(sig_.size()) + " arguments (" + std::to_string(given) + " given)");
  std::vector<bool> set(sig_.size(), false);
  for (Py_ssize_t k = 0; k < given; ++k) {
    values_[k] = args[k + skip];
    set[k] = true;
  }
  bp::list keys = kw.keys();
  for (Py_ssize_t k = 0; k < bp::len(keys); ++k) {
    const std::string key = bp::extract<std::string>(bp::str(keys[k]))();
    std::size_t j = 0;
    while (j < sig_.size() && key != sig_[j].name) ++j;
    if (j == sig_.size()) fail("got an unexpected keyword argument '" + key + "'");
    if (set[j]) fail("got multiple values for argument '" + key + "'");
    values_[j] = kw[keys[k]];
    set[j] = true;
  }
  for (std::size_t j = 0; j < sig_.size(); ++j)
    if (!set[j]) {
      if (sig_[j].required) fail("missing the required argument '" + std::string(sig_[j].name) + "'");
      values_[j] = sig_[j].deflt;
    }
}

bp::object CallArgs::operator[](const char* name) const {
  for (std::size_t j = 0; j < sig_.size(); ++j)
    if (std::string(sig_[j].name) == name) return values_[j];
  throw std::logic_error("CallArgs: no parameter " + std::string(name));
}

std::string CallArgs::signature() const {
  std::string s = func_ + "(";
  for (std::size_t j = 0; j < sig_.size(); ++j) {
    s += (j ? ", " : "") + std::string(sig_[j].name);
    if (!sig_[j].required) s += "=" + std::string(bp::extract<std::string>(bp::object(sig_[j].deflt).attr("__repr__")())());
  }
  return s + ")";
}

}  // namespace py
}  // namespace yadefiber
