#!/bin/bash
# Install yade-fiber's build and test dependencies from Debian's archive (Debian 12, as root).
# Skips apt-get when every package is already installed.
set -euo pipefail
PKGS=(
  yade                       # the front end we join (2023.02a), also brings python3 numpy
  python3-dev                # Debian's Python 3.11 headers (yade runs /usr/bin/python3.11)
  libboost-python-dev        # Boost.Python, the binding library YADE itself uses
  libboost-numpy-dev         # Boost.Python numpy arrays
  libeigen3-dev              # Vector3/Matrix3 (YADE's own types are Eigen doubles)
  cmake g++ make
  libgtest-dev               # C++ unit tests
  libcgal-dev                # CGAL (header-only): the pore space's periodic Delaunay triangulation
  python3-numpy python3-matplotlib python3-pytest
  python3-yaml               # tests/data/reference.yaml, the core's reference data
  lammps openmpi-bin         # independent code for the LAMMPS export test and the benchmark
  xvfb xauth                 # headless X server: the GUI test runs yade's 3D view under Xvfb
  python3-vtk9               # VTK library: yadefiber.paraview writes the ParaView files (as YADE's recorders)
  python3-lammps             # LAMMPS's Python module: the MPI compression driver (yadefiber.lammps_compress)
  liblammps-dev              # the liblammps.so link python3-lammps loads (liblammps0 has only .so.0)
  python3-mpi4py             # MPI from Python: the driver's per-fiber centres and gathers
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "deps: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${missing[@]}"
else
  echo "deps: all Debian packages present"
fi
