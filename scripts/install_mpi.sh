#!/usr/bin/env bash
# The MPI extra from binaries where there are some: Debian's PETSc 3.18 (with hypre and MUMPS) and
# Open MPI, then mpi4py and petsc4py compiled against them for this Python (about 8 minutes on two
# cores; pip's own route, `pip install 'grainpolar[mpi]'`, compiles PETSc too: about 35 minutes).
# Debian 12 (bookworm) or a derivative; run as root or with sudo.  PYTHON picks the interpreter.
set -euo pipefail
PY=${PYTHON:-python}
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends \
    libpetsc-real3.18-dev libopenmpi-dev openmpi-bin
PETSC_DIR=$(ls -d /usr/lib/petscdir/petsc3.18/*-real | head -n 1)
export PETSC_DIR
# petsc4py 3.18 needs Cython < 3 and numpy's headers at build time: build it in this environment
$PY -m pip install -q 'cython<3' setuptools wheel numpy
$PY -m pip install -q --no-binary mpi4py 'mpi4py>=3.1'   # against Debian's Open MPI, which PETSc uses
$PY -m pip install -q --no-build-isolation 'petsc4py==3.18.5'
$PY -c "from mpi4py import MPI; import petsc4py; petsc4py.init([]); from petsc4py import PETSc; print('mpi4py', MPI.Get_library_version().splitlines()[0], '| PETSc', PETSc.Sys.getVersion())"
