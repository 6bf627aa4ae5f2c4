"""Unorganized PLY point clouds (``vertex`` element with x, y, z and optional red, green, blue).

A small numpy parser for ``ascii``, ``binary_little_endian`` and
``binary_big_endian`` files; other elements (faces, ...) after the vertices
are ignored.  A PLY cloud has no grid: it loads as a 1 x N PointCloud, which
can be stored and inspected but not segmented (``perceive`` needs a grid).
Only measured points are written (PLY has no notion of missing points).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from keylfd.errors import FormatError
from keylfd.perception.cloud import PointCloud

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


def write_ply(path: str | Path, cloud: PointCloud, binary: bool = True) -> None:
    """Write the measured points of a cloud as PLY (x y z float, red green blue uchar)."""
    pts = cloud.points().astype(np.float32)
    cols = cloud.colors()
    header = (
        f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
        f"comment keylfd frame {cloud.frame}\n"
        f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            rec = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                             ("red", "u1"), ("green", "u1"), ("blue", "u1")])
            rec["x"], rec["y"], rec["z"] = pts.T
            rec["red"], rec["green"], rec["blue"] = cols.T
            f.write(rec.tobytes())
        else:
            f.write("".join(f"{x:.9g} {y:.9g} {z:.9g} {r} {g} {b}\n"
                            for (x, y, z), (r, g, b) in zip(pts.tolist(), cols.tolist())).encode("ascii"))


def read_ply(path: str | Path, frame: str = "world") -> PointCloud:
    """Read the vertices of a PLY file into a 1 x N PointCloud.

    Raises
    ------
    FormatError
        Naming the file and the header field for a bad magic line, format,
        element or property, or truncated data.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise FormatError(f"{path}: cannot read: {err.strerror}") from None
    if not raw.startswith(b"ply"):
        raise FormatError(f"{path}: magic: expected a file starting with 'ply'")
    end = raw.find(b"end_header")
    if end < 0:
        raise FormatError(f"{path}: end_header: missing (truncated header?)")
    body_start = raw.find(b"\n", end) + 1
    lines = raw[:end].decode("ascii", errors="replace").splitlines()[1:]
    fmt, elements = None, []  # elements: [name, count, [(prop, dtype or None for lists)]]
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in _FORMATS:
                raise FormatError(f"{path}: format: expected one of {', '.join(_FORMATS)}, got {line!r}")
            fmt = words[1]
        elif words[0] == "element":
            try:
                elements.append([words[1], int(words[2]), []])
            except (IndexError, ValueError):
                raise FormatError(f"{path}: element: expected 'element NAME COUNT', got {line!r}") from None
        elif words[0] == "property" and elements:
            if len(words) >= 2 and words[1] == "list":
                elements[-1][2].append((words[-1], None))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1][2].append((words[2], _TYPES[words[1]]))
            else:
                raise FormatError(f"{path}: property: unsupported {line!r}")
        else:
            raise FormatError(f"{path}: header: unexpected line {line!r}")
    if fmt is None:
        raise FormatError(f"{path}: format: missing from the header")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise FormatError(f"{path}: element vertex: missing from the header")
    if any(dt is None for e in elements[: names.index("vertex") + 1] for _, dt in e[2]):
        raise FormatError(f"{path}: property list: list properties before or in 'vertex' are not supported")
    vertex = elements[names.index("vertex")]
    props = [p for p, _ in vertex[2]]
    for axis in "xyz":
        if axis not in props:
            raise FormatError(f"{path}: property {axis}: missing from element vertex")
    if vertex[1] <= 0:
        raise FormatError(f"{path}: element vertex: no vertices")
    body = raw[body_start:]
    skip = elements[: names.index("vertex")]
    if fmt == "ascii":
        data = _read_ascii(path, body, sum(e[1] for e in skip), vertex)
    else:
        order = _FORMATS[fmt]
        offset = sum(e[1] * np.dtype([(p, order + dt) for p, dt in e[2]]).itemsize for e in skip)
        rec = np.dtype([(p, order + dt) for p, dt in vertex[2]])
        if len(body) < offset + vertex[1] * rec.itemsize:
            raise FormatError(f"{path}: element vertex: truncated, expected {vertex[1]} vertices")
        data = np.frombuffer(body, dtype=rec, count=vertex[1], offset=offset)
    xyz = np.stack([np.asarray(data[a], dtype=np.float64) for a in "xyz"], axis=1)[None]
    if not np.isfinite(xyz).all():
        raise FormatError(f"{path}: element vertex: non-finite coordinates")
    if all(c in props for c in ("red", "green", "blue")):
        rgb = np.stack([np.asarray(data[c]) for c in ("red", "green", "blue")], axis=1)
        rgb = np.clip(rgb, 0, 255).astype(np.uint8)[None]
    else:
        rgb = np.zeros_like(xyz, dtype=np.uint8)
    return PointCloud(xyz, rgb, frame)


def _read_ascii(path: Path, body: bytes, skip: int, vertex: list) -> dict[str, np.ndarray]:
    count, props = vertex[1], [p for p, _ in vertex[2]]
    lines = body.decode("ascii", errors="replace").splitlines()[skip : skip + count]
    if len(lines) < count:
        raise FormatError(f"{path}: element vertex: truncated, {len(lines)} of {count} vertex lines")
    try:
        table = np.loadtxt(lines, dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise FormatError(f"{path}: element vertex: bad vertex line ({err})") from None
    if table.shape[1] != len(props):
        raise FormatError(
            f"{path}: element vertex: {table.shape[1]} values per line, {len(props)} properties")
    return {p: table[:, i] for i, p in enumerate(props)}
