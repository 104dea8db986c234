cmake_minimum_required(VERSION 3.18)
project(yadefiber VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(FIBER_NATIVE "Optimise for this machine's CPU (-march=native)" ON)
option(FIBER_SANITIZE "Build the C++ tests with AddressSanitizer and UBSan (no Python module)" OFF)
option(FIBER_TESTS "Build the tests" ON)

# YADE runs Debian's /usr/bin/python3.11: build against it, not a python3 first on PATH.
set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python used by yade")
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
set(FIBER_PY_SUFFIX "${Python3_VERSION_MAJOR}${Python3_VERSION_MINOR}")
find_package(Boost 1.74 REQUIRED COMPONENTS python${FIBER_PY_SUFFIX} numpy${FIBER_PY_SUFFIX})

# -fno-math-errno: the core never reads errno, and without it std::sqrt in a loop does not
# vectorize (it might have to set errno). -fno-trapping-math: nor does it enable floating-point
# traps or read the exception flags; without it GCC does not vectorize a select between
# floating-point values computed in every lane (it will not speculate an operation that might
# trap) unless the target has masked operations: the bonded pass of an AVX2 build ran scalar
# (docs/PERFORMANCE.md, "-fno-trapping-math"). Neither flag changes a value.
add_compile_options(-Wall -Wextra -Wno-unused-parameter -fno-math-errno -fno-trapping-math)
if(FIBER_NATIVE AND NOT FIBER_SANITIZE)
  add_compile_options(-march=native)
endif()
if(FIBER_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

# ---- the C++ core: explicit source list --------------------------------------------------
add_library(fibercore STATIC
  pkg/fiber/core/Types.cpp
  pkg/fiber/core/PeriodicCell.cpp
  pkg/fiber/neighbors/NeighborList.cpp
  pkg/fiber/core/FiberNetwork.cpp
  pkg/fiber/forces/ForcePass.cpp
  pkg/fiber/forces/BondedForces.cpp
  pkg/fiber/forces/Observables.cpp
  pkg/fiber/parallel/ThreadDomains.cpp
  pkg/fiber/parallel/SplitRun.cpp
  pkg/fiber/core/NetworkGenerator.cpp
  pkg/fiber/core/Contacts.cpp
  pkg/fiber/core/CrossLinks.cpp
  pkg/fiber/forces/CrossLinkForces.cpp
  pkg/fiber/relax/Integrator.cpp
  pkg/fiber/relax/QuenchedVerletIntegrator.cpp
  pkg/fiber/relax/FireIntegrator.cpp
)
# headers are included by their folder: "core/FiberNetwork.hpp", "forces/ForceLaws.hpp", ...
target_include_directories(fibercore PUBLIC pkg/fiber)
target_link_libraries(fibercore PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX)

# ---- the Python module, staged as build/python/yadefiber ------------------------------
set(FIBER_STAGE ${CMAKE_BINARY_DIR}/python)
if(NOT FIBER_SANITIZE)
  Python3_add_library(_yadefiber MODULE
    pkg/fiber/python/src/Module.cpp
    pkg/fiber/python/src/Converters.cpp
    pkg/fiber/python/src/PyNetwork.cpp
    pkg/fiber/python/src/PyCrossLinks.cpp
    pkg/fiber/python/src/PyIntegrators.cpp
  )
  target_link_libraries(_yadefiber PRIVATE fibercore Boost::python${FIBER_PY_SUFFIX} Boost::numpy${FIBER_PY_SUFFIX})
  set_target_properties(_yadefiber PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${FIBER_STAGE}/yadefiber)
  configure_file(pkg/fiber/python/_version.py.in ${FIBER_STAGE}/yadefiber/_version.py @ONLY)
  file(GLOB FIBER_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/pkg/fiber/python/yadefiber/*.py)
  add_custom_target(yadefiber_py ALL
    COMMAND ${CMAKE_COMMAND} -E make_directory ${FIBER_STAGE}/yadefiber
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${FIBER_PY_SOURCES} ${FIBER_STAGE}/yadefiber/
    DEPENDS ${FIBER_PY_SOURCES})

  # install next to Debian's python3: /usr/local/lib/python3.11/dist-packages is on yade's path
  set(FIBER_PY_INSTALL_DIR "lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/dist-packages"
      CACHE STRING "Install dir of the yadefiber package, relative to the prefix")
  install(TARGETS _yadefiber LIBRARY DESTINATION ${FIBER_PY_INSTALL_DIR}/yadefiber)
  install(FILES ${FIBER_PY_SOURCES} ${FIBER_STAGE}/yadefiber/_version.py DESTINATION ${FIBER_PY_INSTALL_DIR}/yadefiber)
endif()

# ---- the pore space: CGAL's periodic Delaunay triangulation (header-only, libcgal-dev) ----
find_package(CGAL 5 REQUIRED)
add_library(fiberpores STATIC pkg/fiber/pores/PoreSpace.cpp)
target_include_directories(fiberpores PUBLIC pkg/fiber)
target_link_libraries(fiberpores PUBLIC CGAL::CGAL)
if(NOT FIBER_SANITIZE)
  Python3_add_library(_pores MODULE pkg/fiber/python/src/PyPores.cpp)
  target_link_libraries(_pores PRIVATE fiberpores Boost::python${FIBER_PY_SUFFIX} Boost::numpy${FIBER_PY_SUFFIX})
  set_target_properties(_pores PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${FIBER_STAGE}/yadefiber)
  install(TARGETS _pores LIBRARY DESTINATION ${FIBER_PY_INSTALL_DIR}/yadefiber)
endif()

# force-evaluation micro-benchmark (bench/force_kernel.cpp: ns per node-evaluation, checksum)
add_executable(force_kernel bench/force_kernel.cpp)
target_link_libraries(force_kernel PRIVATE fibercore)

if(FIBER_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
