#!/bin/bash
# Install everything: Debian packages, build (Release), install the yadefiber module next to
# Debian's python3 (/usr/local/lib/python3.11/dist-packages, on yade's path).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
cmake --install build
echo "installed: $(/usr/bin/python3 -c 'import yadefiber; print(yadefiber.__file__, yadefiber.__version__)')"
