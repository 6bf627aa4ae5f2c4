"""Atomic, pickle-free ``.npz`` containers with a JSON manifest and a checksum.

keylfd's user-facing files (demonstration sets, skills) are one ``.npz`` each:
a JSON manifest stored as a unicode array under ``"manifest"`` plus float64
arrays.  The manifest names the format and its version and holds the SHA-256
of the arrays, so that a truncated, edited or foreign file is rejected with a
:class:`~keylfd.errors.FormatError` instead of being half-read.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path
from collections.abc import Callable
from typing import Any, BinaryIO

import numpy as np

from keylfd.errors import FormatError


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h.update(key.encode())
        h.update(str(a.dtype).encode())
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_container(path: str | os.PathLike, fmt: str, version: int, manifest: dict[str, Any],
                    arrays: dict[str, np.ndarray]) -> Path:
    """Write ``manifest`` and ``arrays`` to ``path`` atomically (temp file + fsync + rename)."""
    path = Path(path)
    if "manifest" in arrays:
        raise ValueError("'manifest' is a reserved array name")
    for key, a in arrays.items():
        if a.dtype == object:
            raise ValueError(f"array {key!r} has dtype object; only numeric arrays are stored")
    head = {"format": fmt, "version": version, "sha256": _digest(arrays), **manifest}
    payload: dict[str, Any] = {"manifest": np.array(json.dumps(head, sort_keys=True))}
    payload.update(arrays)
    return atomic_write(path, lambda fh: np.savez_compressed(fh, **payload))


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """Write a file so that ``path`` holds either its old content or the whole new one.

    ``write(fh)`` fills a temporary file in the same directory (created if missing); it is
    flushed, fsynced and renamed over ``path``.  If ``write`` raises, the temporary file is
    removed and ``path`` is untouched: nothing half-written is ever seen under its name.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


#: First bytes of a zip archive (an .npz) and of a .npy array.
_MAGIC = {".npz": (b"PK\x03\x04", b"PK\x05\x06"), ".npy": (b"\x93NUMPY",)}


def check_numpy_file(path: str | os.PathLike, kind: str, expected: str) -> None:
    """Raise a FormatError unless ``path`` starts like a ``kind`` (".npz" or ".npy") file.

    ``expected`` says what the file should have been.  Without this, numpy takes any
    other file for a pickle and its error suggests loading it unsafely
    (``allow_pickle``), which keylfd never does.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(6)
    except OSError as err:
        raise FormatError(f"{path}: cannot read: {err.strerror or err}") from None
    if not head.startswith(_MAGIC[kind]):
        found = "an empty file" if not head else "a text file" if _is_text(head) else "another binary format"
        raise FormatError(f"{path}: not a {kind} file ({found}); expected {expected}")


def _is_text(head: bytes) -> bool:
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def read_container(path: str | os.PathLike, fmt: str,
                   version: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a container written by :func:`write_container`, checking format, version and checksum."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    check_numpy_file(path, ".npz", f"a {fmt} file written by keylfd")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError, KeyError) as err:
        raise FormatError(f"{path}: not a readable keylfd {fmt} file (truncated or another format): "
                          f"{err}") from None
    raw = arrays.pop("manifest", None)
    if raw is None or raw.dtype.kind != "U" or raw.shape != ():
        raise FormatError(f"{path}: no keylfd manifest; expected a {fmt} file written by keylfd")
    try:
        manifest = json.loads(str(raw))
    except json.JSONDecodeError as err:
        raise FormatError(f"{path}: manifest is not valid JSON: {err}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != fmt:
        got = manifest.get("format") if isinstance(manifest, dict) else None
        raise FormatError(f"{path}: format {got!r}, expected {fmt!r}")
    if manifest.get("version") != version:
        raise FormatError(
            f"{path}: {fmt} format version {manifest.get('version')!r}, this keylfd reads version {version}")
    if manifest.get("sha256") != _digest(arrays):
        raise FormatError(f"{path}: checksum mismatch: the file was edited or damaged after it was written")
    return manifest, arrays


def refuse_overwriting_input(output: str | os.PathLike, inputs: list[str | os.PathLike],
                             option: str = "-o/--output") -> None:
    """Raise a FormatError if ``output`` names one of ``inputs`` (same path, a link to it, the same file).

    keylfd never replaces what a command reads: ``keylfd learn demos.npz -o demos.npz`` would
    lose the demonstrations.
    """
    out = Path(output)
    for given in inputs:
        inp = Path(given)
        same = os.path.abspath(out) == os.path.abspath(inp)
        if not same and out.exists() and inp.exists():
            try:
                same = os.path.samefile(out, inp)
            except OSError:
                same = False
        if same:
            raise FormatError(f"{option} {out}: is the input file {inp}; writing it would replace the input "
                              f"(choose another output file)")
