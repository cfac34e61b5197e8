"""Reading segmented scenes as `firmware-sim plan` takes them: one PLY file per object.

A small reader for the files point-cloud tools write (ASCII, binary little- and big-endian):
the `x`, `y`, `z` and optional `red`, `green`, `blue` properties of the `vertex` element;
other properties are ignored, and other elements are skipped where their size is known
(scalar properties, or any element in ASCII files). Colours come back as stored (0-255
integers or 0-1 floats); `Model.plan` takes either.
"""

import os
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_ply(path) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """One object's `(points, colours)`: `(n, 3)` float32 points and `(n, 3)` colours or None."""
    path = os.fspath(path)
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file")
    body = data[data.index(b"\n", end) + 1:]
    fmt = None
    elements = []  # (name, count, [(prop, dtype or ('list', count dtype, item dtype))])
    for line in data[:end].decode("ascii", "replace").splitlines():
        w = line.split()
        if not w:
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "element":
            elements.append((w[1], int(w[2]), []))
        elif w[0] == "property" and elements:
            if w[1] == "list":
                elements[-1][2].append((w[4], ("list", _TYPES[w[2]], _TYPES[w[3]])))
            else:
                elements[-1][2].append((w[2], _TYPES[w[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"{path}: unsupported PLY format {fmt!r}")
    vertex = None
    if fmt == "ascii":
        lines = body.decode("ascii", "replace").splitlines()
        at = 0
        for name, count, props in elements:
            if name == "vertex":
                if any(isinstance(t, tuple) for _, t in props):
                    raise ValueError(f"{path}: list properties on vertices are not supported")
                rows = np.array([l.split()[: len(props)] for l in lines[at: at + count]], dtype=np.float64).reshape(count, len(props))
                vertex = {p: rows[:, i].astype(t) for i, (p, t) in enumerate(props)}
                break
            at += count
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        offset = 0
        for name, count, props in elements:
            if any(isinstance(t, tuple) for _, t in props):
                if name == "vertex":
                    raise ValueError(f"{path}: list properties on vertices are not supported")
                raise ValueError(f"{path}: element {name!r} with list properties before the vertices")
            dt = np.dtype([(p, order + t) for p, t in props])
            if name == "vertex":
                rec = np.frombuffer(body, dtype=dt, count=count, offset=offset)
                vertex = {p: rec[p] for p, _ in props}
                break
            offset += dt.itemsize * count
    if vertex is None or not all(k in vertex for k in "xyz"):
        raise ValueError(f"{path}: no vertex element with x, y and z")
    points = np.stack([vertex[k] for k in "xyz"], axis=1).astype(np.float32)
    have = [k in vertex for k in ("red", "green", "blue")]
    if any(have) and not all(have):
        raise ValueError(f"{path}: colours need all of red, green and blue")
    colours = np.stack([vertex[k] for k in ("red", "green", "blue")], axis=1) if all(have) else None
    return points, colours


def scene_files(scene) -> List[Path]:
    """The `.ply` files of a directory in file-name order (the object order), or the files given."""
    if isinstance(scene, (str, os.PathLike)) and Path(scene).is_dir():
        files = sorted(p for p in Path(scene).iterdir() if p.suffix == ".ply")
        if not files:
            raise ValueError(f"{scene}: no .ply files (one file per segmented object)")
        return files
    if isinstance(scene, (str, os.PathLike)):
        return [Path(scene)]
    return [Path(p) for p in scene]


def read_scene(scene) -> Tuple[List[np.ndarray], List[Optional[np.ndarray]]]:
    """A scene as `firmware-sim plan` reads it: `(points, colours)`, one entry per object, from
    a directory (every `*.ply` in file-name order) or a list of files."""
    objs = [read_ply(p) for p in scene_files(scene)]
    return [o[0] for o in objs], [o[1] for o in objs]
