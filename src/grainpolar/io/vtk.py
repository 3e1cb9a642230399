"""ParaView output (VTK XML ``.vtu``: particles and contacts written directly, meshes through meshio).

Public functions::

    write_particles_vtu(path, packing, results)   particles as points with per-method fields
    write_contacts_vtu(path, packing, contacts, results)   contacts as lines with forces
    write_mesh_vtu(path, mfem_result)             the MFEM mesh with nodal fields
    write_pvd(path, files)                        a ParaView collection of those files

Every array is written with the entity on the leading axis.  Vectors have 3
components (z = 0 in 2D) and tensors 9, row-major ``T[j, k]`` at ``3 j + k``
(ParaView's order), with the project's index convention: the first index is
the direction of the branch vector (the face normal), ``s_jk = (1/2V) sum l_j f_k``.
2D tensors are padded with zeros; the 2D couple stress is the vector
``(m13, m23, 0)``.

The particle and contact files hold every array once, binary, appended raw
after the XML header (:func:`_write_raw`), uncompressed by default:
``compression="lz4"`` (VTK's ``vtkLZ4DataCompressor``, ParaView >= 5.5;
meshio cannot read it) or ``"zlib"`` (``vtkZLibDataCompressor`` level 1,
what every VTK reader and meshio read) compress them in blocks of 1 MiB
on two threads.  At 2D 1e6 disks, one method (186 MB of arrays, half of
them the zeros of 2D vectors and tensors padded to 3D): raw 0.47 s, lz4
0.60 s and 64 % of the bytes, zlib 2.24 s and 55 % (docs/performance.md).

In ParaView, show the particles with the "Point Gaussian" representation,
"Scale By Array" = ``radius`` (the points are ``vertex`` cells); colour by
any ``<method>_...`` array.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import OutputError, ParameterError

__all__ = ["COMPRESSORS", "method_key", "particle_fields", "write_particles_vtu", "write_contacts_vtu",
           "write_mesh_vtu", "write_pvd"]

#: ``compression=`` of the particle and contact files: None (raw), "lz4", "zlib" -> VTK's compressor name
COMPRESSORS = {None: None, "lz4": "vtkLZ4DataCompressor", "zlib": "vtkZLibDataCompressor"}
_BLOCK = 1 << 20  # uncompressed bytes per compressed block


def method_key(name: str) -> str:
    """A method name as an array-name prefix: ``'mfem-no-rotation'`` -> ``'mfem_no_rotation'``."""
    key = re.sub(r"[^0-9A-Za-z_]+", "_", str(name)).strip("_")
    if not key:
        raise ParameterError(f"method name {name!r} has no letters or digits")
    return key


def _points(x: np.ndarray, dtype=np.float64) -> np.ndarray:
    pts = np.zeros((x.shape[0], 3), dtype=dtype)
    pts[:, : x.shape[1]] = x
    return pts


def _movement_fields(movements: np.ndarray, dim: int, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (K, 3) and rotation ((K,) in 2D, (K, 3) in 3D) from (K, 3) / (K, 6) movements."""
    disp = _points(movements[:, :dim], dtype)
    rot = movements[:, 2] if dim == 2 else movements[:, 3:6]
    return disp, np.ascontiguousarray(rot, dtype=dtype)


def _stress_fields(stresses: np.ndarray, dim: int, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Cauchy stress (K, 9) and couple stress ((K, 3) in 2D, (K, 9) in 3D).

    2D input ``(s11, s12, s21, s22, m13, m23)``; 3D input 9 Cauchy then 9
    couple components, each row-major in ``(j, k)``.
    """
    if dim == 3:
        return np.ascontiguousarray(stresses[:, :9], dtype), np.ascontiguousarray(stresses[:, 9:18], dtype)
    s = np.zeros((stresses.shape[0], 9), dtype=dtype)
    s[:, [0, 1, 3, 4]] = stresses[:, :4]
    m = np.zeros((stresses.shape[0], 3), dtype=dtype)
    m[:, :2] = stresses[:, 4:6]
    return s, m


def _check(arr, name, shape) -> np.ndarray:
    arr = np.asarray(arr, dtype=float)
    if arr.shape != shape:
        raise ParameterError(f"{name}: expected shape {shape}, got {arr.shape}")
    return arr


def particle_fields(packing, results: dict | None = None, float32: bool = False) -> dict:
    """The point data of :func:`write_particles_vtu`, name -> array (the fields in float32 with ``float32``).

    Returns
    -------
    dict
        ``radius`` (N,), ``id`` (N,) and per method ``<m>_displacement`` (N, 3),
        ``<m>_rotation`` (N,) in 2D / (N, 3) in 3D [rad], ``<m>_stress`` (N, 9),
        ``<m>_couple_stress`` (N, 3) in 2D / (N, 9) in 3D and ``<m>_removed``
        (N,), 1 for particles left out of the solve (rattlers).
    """
    n, d = packing.n, packing.dim
    ndof, ncomp = (3, 6) if d == 2 else (6, 18)
    fd = np.float32 if float32 else np.float64  # built in the written precision: no float64 copy first
    data = {"radius": np.asarray(packing.radii, dtype=fd), "id": np.asarray(packing.ids, dtype=np.int64)}
    seen = {}
    for name, res in (results or {}).items():
        key = method_key(name)
        if key in seen:
            raise ParameterError(f"methods {seen[key]!r} and {name!r} both give array names {key!r}_...")
        seen[key] = name
        mov = _check(res.movements, f"{name}: movements", (n, ndof))
        sig = _check(res.stresses, f"{name}: stresses", (n, ncomp))
        data[f"{key}_displacement"], data[f"{key}_rotation"] = _movement_fields(mov, d, fd)
        data[f"{key}_stress"], data[f"{key}_couple_stress"] = _stress_fields(sig, d, fd)
        removed = getattr(res, "removed", None)
        data[f"{key}_removed"] = (np.zeros(n) if removed is None else np.asarray(removed)).astype(np.int8)
    return data


def _vtu_path(path) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".vtu":
        raise ParameterError(f"path: expected a .vtu file, got {path.name!r}")
    return path


_VTK_TYPES = {"f8": "Float64", "f4": "Float32", "i8": "Int64", "i4": "Int32", "i1": "Int8", "u1": "UInt8"}
#: VTK cell type numbers of the cells written by :func:`_write_raw`.
_VTK_VERTEX, _VTK_LINE = 1, 3


def _little(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind == "b":
        a = a.astype(np.uint8)
    code = a.dtype.kind + str(a.dtype.itemsize)
    if code not in _VTK_TYPES:
        a, code = a.astype(np.float64), "f8"
    return np.ascontiguousarray(a, dtype=np.dtype(code).newbyteorder("<"))


def _compressor(compression):
    """The block compressor ``bytes -> bytes`` of ``compression`` (a key of :data:`COMPRESSORS`)."""
    if compression not in COMPRESSORS:
        msg = f"compression: expected one of None, 'lz4', 'zlib', got {compression!r}"
        raise ParameterError(msg)
    if compression == "zlib":
        import zlib

        return lambda b: zlib.compress(b, 1)
    import pyarrow as pa

    return lambda b: pa.compress(b, codec="lz4_raw", asbytes=True)


def _compressed(arrays: list, compression) -> list:
    """Each array as VTK's compressed appended data: the UInt64 header then the blocks (one bytes per array)."""
    from concurrent.futures import ThreadPoolExecutor

    fn = _compressor(compression)
    views = [memoryview(a).cast("B") if a.size else memoryview(b"") for a in arrays]
    spans = [[v[k:k + _BLOCK] for k in range(0, len(v), _BLOCK)] for v in views]
    with ThreadPoolExecutor(max_workers=2) as pool:  # zlib and lz4 let go of the GIL
        done = iter(list(pool.map(fn, [b for blocks in spans for b in blocks])))
    out = []
    for v, blocks in zip(views, spans):
        packed = [next(done) for _ in blocks]
        last = len(v) - (len(blocks) - 1) * _BLOCK if blocks else 0
        head = np.array([len(blocks), _BLOCK, last] + [len(b) for b in packed], dtype="<u8").tobytes()
        out.append(b"".join([head, *packed]))
    return out


def _single(arrays: dict) -> dict:
    """The float64 arrays of a field dict as float32 (7 significant digits: what ParaView draws)."""
    return {k: a.astype(np.float32) if a.dtype == np.float64 else a for k, a in arrays.items()}


def _write_raw(path: Path, points: np.ndarray, cells: np.ndarray, cell_type: int, point_data: dict,
               cell_data: dict, compression=None, float32: bool = False) -> None:
    """A ``.vtu`` of one cell type with every array appended raw (binary, written once).

    Parameters
    ----------
    points : ndarray, shape (N, 3)
    cells : ndarray of int, shape (C, k)
        Point indices of each cell (k per cell).
    cell_type : int
        The VTK cell type of all cells.
    point_data, cell_data : dict of str -> ndarray, shape (N,) / (N, m) and (C,) / (C, m)
    compression : {None, "lz4", "zlib"}
        None: each array as it is behind its ``UInt64`` byte count; else
        VTK's blocked compressed layout (:func:`_compressed`).
    float32 : bool
        The float fields (not the points) as ``Float32``: half the bytes.

    Notes
    -----
    Large outputs are bound by writing, not by compressing: the arrays are
    float64 fields whose mantissas zlib cannot shrink (level 6 saved 5 % of
    their bytes at 1e5 disks and took most of the time), so they go to the
    file as they are, each once, behind VTK's ``UInt64`` byte count.
    """
    c, k = cells.shape
    if float32:
        point_data, cell_data = _single(point_data), _single(cell_data)
    blocks = [("Points", _little(points))]
    # Int32 connectivity and offsets where they fit (VTK reads any integer type): 36 MB less at 3e6 contacts
    index = np.int32 if max(points.shape[0], c * k) < 2**31 else np.int64
    blocks += [("connectivity", _little(cells.astype(index, copy=False).ravel())),
               ("offsets", _little(np.arange(1, c + 1, dtype=index) * k)),
               ("types", _little(np.full(c, cell_type, dtype=np.uint8)))]
    pd = [(name, _little(a)) for name, a in point_data.items()]
    cd = [(name, _little(a)) for name, a in cell_data.items()]
    keyed = blocks + [("p:" + n, a) for n, a in pd] + [("c:" + n, a) for n, a in cd]
    # The appended blocks in the reverse of the XML's order.  VTK reads each at its offset, in any order;
    # meshio re-encodes the raw blocks one by one as base64 and relabels each array's offset, and then
    # looks up the next raw offset among all arrays: in XML order it could find an array already relabelled
    # to that number (files of 4, 28, 36, 44 particles were unreadable).  Reversed, the array it looks for
    # comes before every relabelled one.
    keyed = keyed[::-1]
    packed = None if compression is None else _compressed([a for _, a in keyed], compression)
    offsets, pos = {}, 0
    for k, (name, a) in enumerate(keyed):
        offsets[name] = pos
        pos += 8 + a.nbytes if packed is None else len(packed[k])

    def array(name, key, a):
        comps = f' NumberOfComponents="{a.shape[1]}"' if a.ndim == 2 else ""  # a scalar array has none
        code = _VTK_TYPES[a.dtype.kind + str(a.dtype.itemsize)]
        label = f' Name="{name}"' if name else ""
        return f'<DataArray type="{code}"{label}{comps} format="appended" offset="{offsets[key]}"/>'

    comp = "" if compression is None else f' compressor="{COMPRESSORS[compression]}"'
    xml = ['<?xml version="1.0"?>',
           f'<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64"{comp}>',
           "<UnstructuredGrid>", f'<Piece NumberOfPoints="{points.shape[0]}" NumberOfCells="{c}">',
           "<Points>", array("", "Points", blocks[0][1]), "</Points>", "<Cells>"]
    xml += [array(n, n, a) for n, a in blocks[1:]]
    xml += ["</Cells>", "<PointData>"] + [array(n, "p:" + n, a) for n, a in pd] + ["</PointData>"]
    xml += ["<CellData>"] + [array(n, "c:" + n, a) for n, a in cd] + ["</CellData>"]
    xml += ["</Piece>", "</UnstructuredGrid>", '<AppendedData encoding="raw">', "_"]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            fh.write("\n".join(xml).encode())
            for k, (_, a) in enumerate(keyed):
                if packed is not None:
                    fh.write(packed[k])
                    continue
                fh.write(np.array([a.nbytes], dtype="<u8").tobytes())
                fh.write(memoryview(a).cast("B") if a.size else b"")
            fh.write(b"\n</AppendedData>\n</VTKFile>\n")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc})") from exc


def write_particles_vtu(path, packing, results: dict | None = None, compression=None, float32: bool = False) -> Path:
    """Write the particles as a point cloud with their fields.

    Parameters
    ----------
    path : str or path-like
        A ``.vtu`` file; parent folders are made.
    packing : Packing
        N particles; points at the centres (z = 0 in 2D).
    results : dict of str -> DemResult, optional
        Method name (``dem``, ``mfem``, ``mfem-no-rotation``, ...) -> result;
        names are sanitised to ``[0-9A-Za-z_]`` for the array prefixes.
    compression : {None, "lz4", "zlib"}
        None (default): uncompressed; see the module notes.
    float32 : bool
        Fields in single precision (the report's ParaView files: half the bytes and the time).

    Returns
    -------
    Path

    Notes
    -----
    The arrays are those of :func:`particle_fields`.
    """
    path = _vtu_path(path)
    _compressor(compression)  # a bad value is an error before anything is computed
    data = particle_fields(packing, results, float32)
    _write_raw(path, _points(packing.centres), np.arange(packing.n)[:, None], _VTK_VERTEX,
               data, {}, compression, float32)
    return path


def write_contacts_vtu(path, packing, contacts, results: dict | None = None, compression=None,
                       float32: bool = False) -> Path:
    """Write the contact network as line cells (centre to centre) with contact forces.

    Parameters
    ----------
    path : str or path-like
        A ``.vtu`` file.
    packing : Packing
    contacts : Contacts
        C contacts.
    results : dict of str -> DemResult, optional
        Per method the cell data ``<m>_force`` (C, 3) (force on particle
        ``i``, tension positive; z = 0 in 2D), ``<m>_normal_force`` (C,)
        (``f . n``, negative in compression) and ``<m>_moment`` ((C,) in 2D,
        (C, 3) in 3D).
    compression : {None, "lz4", "zlib"}
        As :func:`write_particles_vtu`.
    float32 : bool
        As :func:`write_particles_vtu`.

    Returns
    -------
    Path
        Cell data also hold ``gap`` (C,) [length] and ``normal`` (C, 3).
    """
    path = _vtu_path(path)
    d = packing.dim
    m = 3 if d == 2 else 6
    _compressor(compression)
    fd = np.float32 if float32 else np.float64  # built in the written precision: no float64 copy first
    normal = np.asarray(contacts.normal, dtype=float)
    cdata = {"gap": np.asarray(contacts.gap, dtype=fd), "normal": _points(normal, fd)}
    for name, res in (results or {}).items():
        key = method_key(name)
        F = _check(res.forces, f"{name}: forces", (contacts.n, m))
        cdata[f"{key}_force"] = _points(F[:, :d], fd)
        cdata[f"{key}_normal_force"] = np.einsum("cd,cd->c", F[:, :d], normal).astype(fd, copy=False)
        cdata[f"{key}_moment"] = np.ascontiguousarray(F[:, 2] if d == 2 else F[:, 3:6], dtype=fd)
    lines = np.stack([contacts.i, contacts.j], axis=1)
    pdata = {"radius": np.asarray(packing.radii, dtype=fd), "id": np.asarray(packing.ids, dtype=np.int64)}
    _write_raw(path, _points(packing.centres), lines, _VTK_LINE, pdata, cdata, compression, float32)
    return path


def write_mesh_vtu(path, mfem_result) -> Path:
    """Write the MFEM mesh with its nodal fields.

    Cells are written by :func:`grainpolar.mfem.write_mesh`: ``quad`` /
    ``quad9`` / ``hexahedron`` / ``hexahedron27`` for orders 1, 2 and VTK
    Lagrange cells (``VTK_LAGRANGE_QUADRILATERAL`` / ``_HEXAHEDRON``) for
    order 3, so ParaView draws the curved higher-order geometry and fields.

    Parameters
    ----------
    path : str or path-like
        A ``.vtu`` file.
    mfem_result : MfemResult
        With ``mesh``, ``nodal`` (M, 3) / (M, 6) and ``nodal_stresses``
        (M, 6) / (M, 18).

    Returns
    -------
    Path
        Point data: ``displacement`` (M, 3), ``rotation`` (M,) in 2D / (M, 3)
        in 3D [rad] (zero without rotation), ``stress`` (M, 9) and
        ``couple_stress`` (M, 3) in 2D / (M, 9) in 3D (the particle stresses
        projected on the nodes); cell data ``particles`` (E,), the particles
        in each element.
    """
    from ..mfem.mesh import write_mesh

    path = _vtu_path(path)
    mesh = getattr(mfem_result, "mesh", None)
    if mesh is None or getattr(mfem_result, "nodal", None) is None:
        raise ParameterError("write_mesh_vtu needs an MFEM result (with mesh and nodal fields)")
    d, M = mesh.dim, mesh.num_nodes
    ndof, ncomp = (3, 6) if d == 2 else (6, 18)
    nodal = _check(mfem_result.nodal, "nodal", (M, ndof))
    pdata = {}
    pdata["displacement"], pdata["rotation"] = _movement_fields(nodal, d)
    if mfem_result.nodal_stresses is not None:
        sig = _check(mfem_result.nodal_stresses, "nodal_stresses", (M, ncomp))
        pdata["stress"], pdata["couple_stress"] = _stress_fields(sig, d)
    cdata = {}
    if getattr(mfem_result, "particles_per_element", None) is not None:
        cdata["particles"] = np.asarray(mfem_result.particles_per_element, dtype=float)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc})") from exc
    write_mesh(path, mesh, point_data=pdata, cell_data=cdata)
    return path


def write_pvd(path, files) -> Path:
    """Write a ParaView collection (``.pvd``) that opens several ``.vtu`` files at once.

    Parameters
    ----------
    path : str or path-like
        A ``.pvd`` file.
    files : sequence of str or path-like, or of (file, name) pairs
        The data sets, relative to the ``.pvd`` file's folder (absolute paths
        are made relative).  Each is one ``part`` of time step 0, named after
        its file stem unless a name is given.

    Returns
    -------
    Path
    """
    from xml.sax.saxutils import quoteattr

    path = Path(path)
    if path.suffix.lower() != ".pvd":
        raise ParameterError(f"path: expected a .pvd file, got {path.name!r}")
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for k, entry in enumerate(files):
        f, name = entry if isinstance(entry, tuple) else (entry, Path(entry).stem)
        f = Path(f)
        if f.is_absolute():
            f = f.relative_to(path.parent.absolute())
        lines.append(f'    <DataSet timestep="0" part="{k}" name={quoteattr(str(name))} file={quoteattr(f.as_posix())}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(lines), encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc})") from exc
    return path
