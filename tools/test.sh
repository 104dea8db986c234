#!/bin/bash
# The whole test suite: dependencies, build, install, C++ unit tests (also under ASan+UBSan),
# Python tests in /usr/bin/python3 and inside `yade -n -x`, and the installed-module check.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install.sh   # deps, Release build, install (the installed-module tests need it)
cmake -S . -B build-asan -DFIBER_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo
cmake --build build-asan -j"$(nproc)" --target fiber_tests
echo "== C++ unit and equivalence tests under AddressSanitizer + UndefinedBehaviorSanitizer"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
  ctest --test-dir build-asan --output-on-failure -L "unit|equivalence" -j"$(nproc)"
echo "== full suite"
ctest --test-dir build --output-on-failure
