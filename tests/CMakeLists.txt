# Test tiers (see README "Tests"): C++ unit and equivalence tests (GoogleTest, < 1 s each), the
# integration tests of the Python module in /usr/bin/python3 and inside `yade -n -x` (seconds each;
# label python), the installed module (label install). Validation runs live in validation/.
find_package(GTest REQUIRED)
include(GoogleTest)

# C++ tiers, one executable and one ctest label each: unit (physics against analytic results,
# finite differences and brute force; the components), equivalence (the performance variants
# give the same bits as the plain passes)
foreach(tier unit equivalence)
  file(GLOB FIBER_TIER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/${tier}/*.cpp)
  add_executable(fiber_${tier}_tests ${FIBER_TIER_TESTS})
  target_link_libraries(fiber_${tier}_tests PRIVATE fibercore GTest::gtest GTest::gtest_main)
  gtest_discover_tests(fiber_${tier}_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "${tier}")
endforeach()
add_custom_target(fiber_tests DEPENDS fiber_unit_tests fiber_equivalence_tests)

if(NOT FIBER_SANITIZE)
  find_program(YADE_EXECUTABLE yade REQUIRED)
  set(FIBER_TEST_ENV "PYTHONPATH=${FIBER_STAGE};FIBER_SOURCE_DIR=${CMAKE_SOURCE_DIR};FIBER_BUILD_DIR=${CMAKE_BINARY_DIR}")
  add_test(NAME python3_tests
    COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python
    WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
  add_test(NAME yade_tests
    COMMAND ${YADE_EXECUTABLE} -n -x ${CMAKE_CURRENT_SOURCE_DIR}/python/run_in_yade.py -q -p no:cacheprovider
            ${CMAKE_CURRENT_SOURCE_DIR}/python
    WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
  set_tests_properties(python3_tests yade_tests PROPERTIES ENVIRONMENT "${FIBER_TEST_ENV}" LABELS "python" TIMEOUT 900)
endif()

# after `cmake --install` (tools/test.sh): the installed module, found with no PYTHONPATH
if(NOT FIBER_SANITIZE)
  add_test(NAME installed_module_yade
    COMMAND env -u PYTHONPATH ${YADE_EXECUTABLE} -n -x ${CMAKE_CURRENT_SOURCE_DIR}/install/check_installed.py)
  add_test(NAME installed_module_python3
    COMMAND env -u PYTHONPATH ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/install/check_installed.py)
  set_tests_properties(installed_module_yade installed_module_python3 PROPERTIES LABELS "install" TIMEOUT 120)
endif()
