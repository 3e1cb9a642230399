"""The case-file methods ``mfem`` and ``mfem-no-rotation`` (registered on import)."""

from __future__ import annotations

from .mesh import Mesh, read_mesh, structured_mesh

__all__ = ["case_mesh", "mfem_method"]


def case_mesh(case, packing) -> Mesh:
    """The mesh of a case: ``[mfem] mesh`` read from file, else a structured one over the box
    (``[mfem] fit = "top"``: stretched to the packing's top surface, :func:`grainpolar.mfem.fitted.surface_mesh`).

    Raises
    ------
    CaseError
        When neither ``elements`` nor ``mesh`` is given, or ``elements`` has
        the wrong length for the packing's dimension.
    """
    spec = case.spec.mfem
    if case.mesh_file is not None:
        return read_mesh(case.mesh_file)
    if spec is None or spec.elements is None:
        raise case.error("method 'mfem' needs [mfem] elements = [nx, ny] (3D: [nx, ny, nz]) or [mfem] mesh = \"file\"")
    if len(spec.elements) != packing.dim:
        msg = f"mfem.elements: expected {packing.dim} positive integers for a {packing.dim}D packing, found {len(spec.elements)}"
        raise case.error(msg)
    if spec.fit == "top":
        from ..errors import ParameterError
        from .fitted import surface_mesh

        try:
            return surface_mesh(packing, spec.elements, spec.order)
        except ParameterError as exc:
            raise case.error(f"mfem.fit: {exc}") from None
    return structured_mesh(packing.extent, spec.elements, spec.order)


def mfem_method(rotation: bool):
    """A case method solving by MFEM with or without rotation.

    The method takes ``progress`` (``progress(stage)``, see
    :func:`grainpolar.mfem.method.solve_mfem`): :func:`grainpolar.case.run_case`
    then reports its stages as ``"solve mfem: assembly"`` and so on; and
    ``elements``, the element sums of a distributed run (``solve_mfem``'s).
    """

    def run(case, packing, contacts, progress=None, elements=None):
        from .method import solve_mfem

        spec = case.spec.mfem
        key = ("mfem-mesh",)
        if key not in case._cache:
            case._cache[key] = case_mesh(case, packing)
        if case.nonlinear:  # contact laws or stages: the same path as the stepping DEM, on the mesh's nodes
            from ..cases.steps import solve_case_steps

            return solve_case_steps(case, packing, contacts, progress=progress,
                                    method="mfem" if rotation else "mfem-no-rotation", mesh=case._cache[key])
        return solve_mfem(
            packing,
            contacts,
            case.springs(packing),
            case._cache[key],
            supports=case.supports(packing),
            loads=case.loads(packing),
            side_tolerance=case.side_tolerance,
            kinematics=spec.kinematics if spec else "affine",
            rotation=rotation,
            support_mode=spec.supports if spec else "nodes",
            solver=case.solver,
            rtol=case.rtol,
            progress=progress,
            elements=elements,
        )

    return run


def _register():
    from ..cases.registry import register_method

    register_method("mfem", mfem_method(rotation=True))
    register_method("mfem-no-rotation", mfem_method(rotation=False))


_register()  # cases/run.py imports this module at its end
