"""Anipose (aniposelib) calibration files.

aniposelib's ``CameraGroup.dump`` writes one TOML table per camera, ``[cam_0]``, ``[cam_1]``, ...
with ``name``, ``size = [width, height]``, ``matrix`` (3x3 intrinsics), ``distortions``
(OpenCV's ``k1, k2, p1, p2, k3``), ``rotation`` (a Rodrigues vector) and ``translation``, both
world-to-camera in OpenCV's convention, plus a ``[metadata]`` table.  That is the convention of
:class:`sklift.cameras.Camera`, so the values map one to one.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import re
import sys
from pathlib import Path

import numpy as np

from sklift.cameras._camera import Camera

if sys.version_info >= (3, 11):  # pragma: no cover - depends on the interpreter
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["read_anipose_calibration", "write_anipose_calibration"]

_CAM_SECTION = re.compile(r"^cam_(\d+)$")
_REQUIRED = ("name", "matrix", "distortions", "rotation", "translation")


def read_anipose_calibration(path, *, return_metadata=False):
    """Read the cameras of an anipose / aniposelib calibration TOML file.

    Camera sections ``[cam_0]``, ``[cam_1]``, ... are read in numeric order (``cam_10`` comes
    after ``cam_2``), whatever their order in the file.

    Parameters
    ----------
    path : str or path-like
        A ``calibration.toml`` written by anipose, aniposelib's ``CameraGroup.dump`` or
        :func:`write_anipose_calibration`.
    return_metadata : bool, default=False
        Also return the ``[metadata]`` table (an empty dict when the file has none).

    Returns
    -------
    cameras : list of Camera
        In the order of the section numbers.
    metadata : dict
        Only when ``return_metadata`` is True.

    Raises
    ------
    ValueError
        If the file is not TOML, has no ``[cam_N]`` section, a section lacks a key, a value has
        the wrong shape, a camera is a fisheye camera, or two cameras share a name.

    See Also
    --------
    write_anipose_calibration : The inverse.
    sklift.triangulation.DLTTriangulator : Accepts the path directly as ``cameras``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from sklift.cameras import Camera
    >>> from sklift.io import read_anipose_calibration, write_anipose_calibration
    >>> cam = Camera("top", K=[[900, 0, 320], [0, 900, 240], [0, 0, 1]], dist=[-0.1, 0, 0, 0, 0],
    ...              R=[0.1, 0.2, 0.3], t=[0, 0, 400], size=(640, 480))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "calibration.toml"
    >>> write_anipose_calibration([cam], path, metadata={"error": 0.3})
    >>> (back,) = read_anipose_calibration(path)
    >>> back.name, back.size, bool(np.allclose(back.R, cam.R, atol=1e-12))
    ('top', (640, 480), True)
    """
    path = Path(os.fspath(path))
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path} is not a text (TOML) file: {exc}.") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path} is not a valid TOML file: {exc}.") from exc

    sections = {}
    for key, value in data.items():
        match = _CAM_SECTION.match(key)
        if match and isinstance(value, dict):
            number = int(match.group(1))
            if number in sections:
                raise ValueError(f"{path} has two sections numbered {number} ({key!r}).")
            sections[number] = (key, value)
    if not sections:
        raise ValueError(
            f"{path} is not an anipose calibration: expected tables [cam_0], [cam_1], ..., got "
            f"top-level keys {sorted(data)}."
        )

    cameras = []
    for number in sorted(sections):
        key, table = sections[number]
        cameras.append(_camera_from_table(table, f"{path} [{key}]"))
    names = [c.name for c in cameras]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"{path}: camera name(s) {dupes} appear in more than one section.")
    if return_metadata:
        metadata = data.get("metadata", {})
        return cameras, dict(metadata) if isinstance(metadata, dict) else {"metadata": metadata}
    return cameras


def _camera_from_table(table, where):
    if table.get("fisheye", False):
        raise ValueError(
            f"{where} is a fisheye camera; sklift's Camera implements OpenCV's pinhole model "
            "with k1, k2, p1, p2, k3 distortion only."
        )
    missing = [k for k in _REQUIRED if k not in table]
    if missing:
        raise ValueError(
            f"{where} lacks key(s) {missing}; an anipose camera has {list(_REQUIRED)} and 'size'."
        )
    fields = {}
    for key, shape in (("matrix", (3, 3)), ("rotation", (3,)), ("translation", (3,))):
        fields[key] = _numeric(table[key], shape, key, where)
    dist = np.ravel(_numeric(table["distortions"], None, "distortions", where))
    if dist.size not in (4, 5) and not (dist.size > 5 and np.all(dist[5:] == 0)):
        raise ValueError(
            f"{where} has {dist.size} distortion coefficients; expected OpenCV's 4 or 5 "
            "(k1, k2, p1, p2[, k3])."
        )
    size = table.get("size")
    if size is not None:
        size = _numeric(size, (2,), "size", where)
        if np.any(size <= 0) or np.any(size != np.round(size)):
            raise ValueError(f"{where} size must be two positive integers, got {size.tolist()}.")
        size = tuple(int(s) for s in size)
    try:
        return Camera(
            str(table["name"]),
            K=fields["matrix"],
            dist=dist,
            R=fields["rotation"],
            t=fields["translation"],
            size=size,
        )
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def _numeric(value, shape, key, where):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        expected = "numbers" if shape is None else f"numbers of shape {shape}"
        raise ValueError(f"{where} {key} must be {expected}, got {value!r}.") from exc
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{where} {key} must have shape {shape}, got {arr.shape}.")
    if not np.isfinite(arr).all():
        raise ValueError(f"{where} {key} contains NaN or inf: {arr.tolist()}.")
    return arr


def write_anipose_calibration(cameras, path, metadata=None):
    """Write cameras as an anipose / aniposelib calibration TOML file.

    The file has the layout of aniposelib's ``CameraGroup.dump``, so ``anipose`` and
    ``aniposelib.cameras.CameraGroup.load`` read it.

    Parameters
    ----------
    cameras : sequence of Camera
        Written as ``[cam_0]``, ``[cam_1]``, ... in this order.
    path : str or path-like
        Output file; overwritten.
    metadata : dict, default=None
        Written as the ``[metadata]`` table. Values must be TOML-representable: str, bool,
        int, float, lists of these, or dicts of these (written as sub-tables).

    See Also
    --------
    read_anipose_calibration : The inverse.

    Notes
    -----
    A camera without an image size is written without ``size``; :func:`read_anipose_calibration`
    reads such a file, but aniposelib needs the size: set it with ``camera.replace(size=(w, h))``.
    aniposelib projects with ``cv2.projectPoints``, which ignores a skew ``K[0, 1]``; a camera
    with skew projects differently there than in sklift (by about ``skew * y / fy`` px).
    aniposelib sorts sections as strings when it loads a file, so with more than 10 cameras it
    reads ``cam_10`` before ``cam_2``; sklift reads them in numeric order.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from sklift.cameras import Camera
    >>> from sklift.io import write_anipose_calibration
    >>> cam = Camera("top", K=[[900, 0, 320], [0, 900, 240], [0, 0, 1]], dist=None,
    ...              R=[0, 0, 0], t=[0, 0, 400], size=(640, 480))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "calibration.toml"
    >>> write_anipose_calibration([cam], path)
    >>> print(path.read_text().splitlines()[1])
    name = "top"
    """
    cameras = list(cameras)
    if not cameras:
        raise ValueError("Expected at least one Camera to write, got none.")
    bad = [type(c).__name__ for c in cameras if not isinstance(c, Camera)]
    if bad:
        raise ValueError(f"Expected sklift.cameras.Camera objects, got {bad}.")
    if metadata is not None and not isinstance(metadata, dict):
        raise ValueError(f"metadata must be a dict or None, got {type(metadata).__name__}.")
    lines = []
    for i, cam in enumerate(cameras):
        lines.append(f"[cam_{i}]")
        lines.append(f"name = {_toml_value(cam.name, 'name')}")
        if cam.size is not None:
            lines.append(f"size = {_toml_value(list(cam.size), 'size')}")
        lines.append(f"matrix = {_toml_value(cam.K.tolist(), 'matrix')}")
        lines.append(f"distortions = {_toml_value(cam.dist.tolist(), 'distortions')}")
        lines.append(f"rotation = {_toml_value(cam.rvec.tolist(), 'rotation')}")
        lines.append(f"translation = {_toml_value(cam.t.tolist(), 'translation')}")
        lines.append("")
    _write_table(lines, "metadata", {} if metadata is None else metadata)
    Path(os.fspath(path)).write_text("\n".join(lines) + "\n", encoding="utf-8")


def _write_table(lines, name, table):
    lines.append(f"[{name}]")
    subtables = {}
    for key, value in table.items():
        if isinstance(value, dict):
            subtables[key] = value
            continue
        lines.append(f"{_toml_key(key)} = {_toml_value(value, key)}")
    lines.append("")
    for key, value in subtables.items():
        _write_table(lines, f"{name}.{_toml_key(key)}", value)


def _toml_key(key):
    key = str(key)
    if re.fullmatch(r"[A-Za-z0-9_-]+", key):
        return key
    return json.dumps(key, ensure_ascii=False)


def _toml_value(value, key):
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        value = float(value)
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        # JSON's escapes of a str without ensure_ascii are valid TOML basic-string escapes.
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, key) for v in value) + "]"
    raise ValueError(
        f"Cannot write {key!r} = {value!r} ({type(value).__name__}) to TOML; use str, bool, int, "
        "float, lists or dicts of these."
    )
