"""The linear DEM beyond one machine: PETSc over MPI.

``mpiexec -n P grainpolar run CASE.toml`` (or ``[solve] solver = "petsc"``)
runs the same case with the particles split among P ranks:

packing (every rank reads it) -> :mod:`.partition` (a space-filling curve,
each rank's particles and their ghost layer) -> contacts detected on each
rank for its own particles -> its rows of the stiffness assembled with the
serial kernels into a PETSc block matrix (:mod:`.dem`) -> CG with GAMG and the
rigid-body modes (:mod:`.petsc`) -> movements gathered on rank 0, which
writes the usual results (:mod:`.case`).

mpi4py and petsc4py are optional (``pip install 'grainpolar[mpi]'``, see
docs/cluster.md); :mod:`.mpi` imports them with a message that says how to
install them.
"""
