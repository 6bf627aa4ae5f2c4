"""Organized PCD files as PCL writes them (``DATA ascii`` and ``DATA binary``).

A small numpy parser (PCL's Python readers pull in heavier dependencies):
fields are read from the header's FIELDS / SIZE / TYPE / COUNT, of which x, y,
z and (optionally) rgb or rgba are used; WIDTH x HEIGHT is the grid.  ``rgb``
is PCL's float32 whose bits are 0x00RRGGBB (``rgba``: uint32 0xAARRGGBB); in
ASCII files PCL >= 1.9 writes it as that unsigned integer, older versions as
the float -- both are read.  Missing points are NaN in x, y, z, as PCL writes
them (``nan`` in ASCII).  ``VIEWPOINT`` (tx ty tz qw qx qy qz) gives the
cloud's viewpoint.  ``DATA binary_compressed`` (LZF) is not supported: convert
with ``pcl_convert_pcd_ascii_binary in.pcd out.pcd 1``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from keylfd.errors import FormatError
from keylfd.perception.cloud import PointCloud

_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
          ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8"}
_REQUIRED = ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "POINTS", "DATA")


def write_pcd(path: str | Path, cloud: PointCloud, binary: bool = True) -> None:
    """Write an organized cloud as PCL would (fields x y z rgb, WIDTH = W, HEIGHT = H)."""
    h, w = cloud.shape
    vp = np.zeros(3) if cloud.viewpoint is None else cloud.viewpoint
    rgb = cloud.rgb.reshape(-1, 3).astype(np.uint32)
    packed = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\n"
        f"TYPE F F F F\nCOUNT 1 1 1 1\nWIDTH {w}\nHEIGHT {h}\n"
        f"VIEWPOINT {vp[0]:.9g} {vp[1]:.9g} {vp[2]:.9g} 1 0 0 0\nPOINTS {h * w}\n"
        f"DATA {'binary' if binary else 'ascii'}\n"
    )
    xyz = cloud.xyz.reshape(-1, 3).astype(np.float32)
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            rec = np.empty(h * w, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
            rec["x"], rec["y"], rec["z"], rec["rgb"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], packed
            f.write(rec.tobytes())
        else:
            lines = [
                f"{x:.9g} {y:.9g} {z:.9g} {c}" if x == x else f"nan nan nan {c}"
                for (x, y, z), c in zip(xyz.tolist(), packed.tolist())
            ]
            f.write(("\n".join(lines) + "\n").encode("ascii"))


def read_pcd(path: str | Path, frame: str = "world") -> PointCloud:
    """Read a PCD file (ASCII or binary) into a PointCloud of shape HEIGHT x WIDTH.

    Raises
    ------
    FormatError
        Naming the file and the header field for a missing/invalid header, an
        unsupported DATA kind or field type, or truncated data.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise FormatError(f"{path}: cannot read: {err.strerror}") from None
    header, body = _split_header(path, raw)
    names = header["FIELDS"]
    n_fields = len(names)
    sizes = _ints(path, header, "SIZE", n_fields)
    counts = _ints(path, header, "COUNT", n_fields) if "COUNT" in header else [1] * n_fields
    types = header["TYPE"]
    if len(types) != n_fields:
        raise FormatError(f"{path}: TYPE: expected {n_fields} entries like FIELDS, got {len(types)}")
    (width,), (height,), (points,) = (_ints(path, header, k, 1) for k in ("WIDTH", "HEIGHT", "POINTS"))
    if width <= 0 or height <= 0 or points != width * height:
        raise FormatError(
            f"{path}: POINTS: expected WIDTH x HEIGHT = {width} x {height} > 0 points, got {points}")
    for axis in "xyz":
        if axis not in names:
            raise FormatError(f"{path}: FIELDS: no '{axis}' field (got {' '.join(names)})")
    dtype = []
    for name, t, s, c in zip(names, types, sizes, counts):
        key = (t.upper(), s)
        if key not in _TYPES:
            raise FormatError(f"{path}: TYPE/SIZE: unsupported field type {t}{s} of '{name}'")
        dtype.append((name if name != "_" else f"_pad{len(dtype)}", _TYPES[key], (c,) if c > 1 else ()))
    kind = header["DATA"][0].lower() if header["DATA"] else ""
    if kind == "binary":
        rec = np.dtype(dtype)
        if len(body) < points * rec.itemsize:
            raise FormatError(
                f"{path}: DATA: truncated, expected {points * rec.itemsize} bytes for POINTS {points}, "
                f"got {len(body)}"
            )
        data = np.frombuffer(body, dtype=rec, count=points)
        cols = {n: data[n] for n in ("x", "y", "z", "rgb", "rgba") if n in names}
    elif kind == "ascii":
        cols = _ascii_columns(path, body, names, counts, points)
    else:
        raise FormatError(
            f"{path}: DATA: '{' '.join(header['DATA'])}' not supported (expected ascii or binary)")
    xyz = np.stack([np.asarray(cols[a], dtype=np.float64) for a in "xyz"], axis=1).reshape(height, width, 3)
    if np.isinf(xyz).any():
        raise FormatError(f"{path}: DATA: infinite coordinates")
    rgb = _unpack_colors(cols, points).reshape(height, width, 3)
    vp = None
    if "VIEWPOINT" in header:
        try:
            vals = [float(v) for v in header["VIEWPOINT"]]
        except ValueError:
            vals = []
        if len(vals) != 7 or not np.isfinite(vals).all():
            raise FormatError(f"{path}: VIEWPOINT: expected 7 numbers tx ty tz qw qx qy qz")
        vp = np.array(vals[:3])
    return PointCloud(xyz, rgb, frame, vp)


def _split_header(path: Path, raw: bytes) -> tuple[dict[str, list[str]], bytes]:
    header: dict[str, list[str]] = {}
    pos = 0
    while "DATA" not in header:
        end = raw.find(b"\n", pos)
        if end < 0:
            missing = [k for k in _REQUIRED if k not in header]
            raise FormatError(
                f"{path}: header: truncated before {missing[0] if missing else 'DATA'} (not a PCD file?)")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        if not key.isupper() or not key.isalpha():
            raise FormatError(f"{path}: header: unexpected line {line[:40]!r} (not a PCD file?)")
        header[key] = vals
    for key in _REQUIRED:
        if key not in header:
            raise FormatError(f"{path}: {key}: missing from the header")
    return header, raw[pos:]


def _ints(path: Path, header: dict[str, list[str]], key: str, n: int) -> list[int]:
    try:
        vals = [int(v) for v in header[key]]
    except ValueError:
        raise FormatError(f"{path}: {key}: expected integers, got {' '.join(header[key])!r}") from None
    if len(vals) != n:
        raise FormatError(f"{path}: {key}: expected {n} value(s), got {len(vals)}")
    return vals


def _ascii_columns(
    path: Path, body: bytes, names: list[str], counts: list[int], points: int
) -> dict[str, np.ndarray]:
    width = sum(counts)
    try:
        table = np.loadtxt(body.decode("ascii", errors="replace").splitlines(), dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise FormatError(
            f"{path}: DATA: not {width} numbers per line as FIELDS/COUNT give ({err})") from None
    if table.shape[0] < points:
        raise FormatError(f"{path}: DATA: truncated, {table.shape[0]} of POINTS {points} lines")
    if table.shape[1] != width:
        raise FormatError(f"{path}: DATA: {table.shape[1]} values per line, FIELDS/COUNT give {width}")
    table = table[:points]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
    cols = {name: table[:, start] for name, start in zip(names, starts)
            if name in ("x", "y", "z", "rgb", "rgba")}
    for key in ("rgb", "rgba"):
        if key in cols:
            v = np.nan_to_num(cols[key])
            if np.all(v == np.floor(v)):
                cols[key] = v.astype(np.uint32)  # PCL >= 1.9 writes the packed colour as an unsigned integer
            else:
                cols[key] = v.astype(np.float32)  # older PCL: the float whose bits pack the colour
    return cols


def _unpack_colors(cols: dict[str, np.ndarray], points: int) -> np.ndarray:
    key = "rgb" if "rgb" in cols else "rgba" if "rgba" in cols else None
    if key is None:
        return np.zeros((points, 3), dtype=np.uint8)
    v = np.asarray(cols[key])
    bits = v.view(np.uint32) if v.dtype == np.float32 else v.astype(np.uint32)
    return np.stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255], axis=1).astype(np.uint8)
