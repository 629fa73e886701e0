"""sklift's calibration file for the orthogonal method: a floor map and height polynomials, JSON.

The orthogonal method (:class:`~sklift.triangulation.OrthogonalTriangulator`) is calibrated by a
homography from bottom-camera pixels to the floor and one polynomial per side camera that turns
a pixel row into a height.  Both are a handful of numbers, so the file is plain JSON: readable
by eye and from any language, diffable under version control, and safe to open (unlike a pickle,
loading it cannot run code).  The layout (``"format": "sklift.orthogonal_calibration"``,
``"version": 1``)::

    {
      "format": "sklift.orthogonal_calibration", "version": 1, "sklift_version": "0.1.0",
      "bottom": "bottom",
      "floor_map": {"H": [[...], [...], [...]], "rmse_mm": 0.2, "camera": null},
      "bottom_camera": null | {"center": [x, y, z]} | {"camera": {...}},
      "height_calibrators": {
        "side1": {"degree": 2, "distance": "floor_position", "camera_position": null,
                  "mean": [...], "scale": [...], "powers": [[...], ...], "coef": [...],
                  "rank": 10, "rmse_mm": 0.3, "residuals_mm": [...]},
        ...
      },
      "triangulator": {"likelihood_threshold": 0.95, "bottom_threshold": 0.6, "fill": "ewma",
                       "span": 5, "max_gap": null, "parallax_correction": false,
                       "side_tolerance": 7.5, "max_speed": 25.0, "outlier_threshold": null},
      "metadata": {...}
    }

``"triangulator"`` holds :class:`~sklift.triangulation.OrthogonalTriangulator`'s settings under
their parameter names (``null`` is None: ``"side_tolerance": null`` turns that outlier test
off); a setting the file lacks (a file from an older sklift has no ``side_tolerance``,
``max_speed`` nor ``outlier_threshold``) takes the triangulator's default.

The floor map takes pixels ``(u, v)`` (undistorted first with ``camera``'s ``K`` and ``dist``
when ``camera`` is given) to the floor: ``[x w, y w, w] = H @ [u, v, 1]``.  A height polynomial
takes its inputs ``Z``, ``[v, x, y]`` (pixel row in the side camera, floor position in mm) for
``"floor_position"`` or ``[v, hypot(x - cx, y - cy)]`` for ``"camera_distance"`` (``cx, cy``
from ``camera_position``), and gives
``z = sum_t coef[t] * prod_j ((Z[j] - mean[j]) / scale[j]) ** powers[t][j]`` in mm.  Cameras are
written as :meth:`sklift.cameras.Camera.to_dict` writes them (OpenCV convention).
"""

from __future__ import annotations

import json
import math
import numbers
import os
from pathlib import Path

import numpy as np
from sklearn.utils._param_validation import (
    InvalidParameterError,
    validate_parameter_constraints,
    validate_params,
)

from sklift.io._anipose import check_focal_lengths
from sklift.io._files import atomic_write
from sklift.utils._plain import number_array, short

__all__ = ["read_orthogonal_calibration", "write_orthogonal_calibration"]

FORMAT = "sklift.orthogonal_calibration"
VERSION = 1

_TRIANGULATOR_PARAMS = (
    "likelihood_threshold",
    "bottom_threshold",
    "fill",
    "span",
    "max_gap",
    "parallax_correction",
    "side_tolerance",
    "max_speed",
    "outlier_threshold",
)


def _a_number(constraint, none):
    """What a numeric setting may be, in words (a bool is no number to the file)."""
    return f"a number or {none}" if None in constraint else "a number"


def _settings_to_json(triangulator):
    """The triangulator's settings, checked, as JSON values (numpy scalars as Python numbers).

    A setting the file could not read back is refused here, before anything is written.
    """
    constraints = type(triangulator)._parameter_constraints
    settings = {}
    for key in _TRIANGULATOR_PARAMS:
        value = getattr(triangulator, key)
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, bool) and "boolean" not in constraints[key]:
            raise ValueError(
                f"The triangulator's {key} must be {_a_number(constraints[key], 'None')}, got "
                f"bool {value!r}."
            )
        settings[key] = value
    try:
        validate_parameter_constraints(
            {k: constraints[k] for k in settings}, settings, caller_name="OrthogonalTriangulator"
        )
    except InvalidParameterError as exc:
        raise ValueError(f"Cannot write the calibration: {exc}") from exc
    return settings


def _check_settings(stored, where):
    """The file's triangulator settings against the triangulator's constraints, key by key."""
    from sklift.triangulation import OrthogonalTriangulator

    unknown = sorted(k for k in stored if k not in _TRIANGULATOR_PARAMS)
    if unknown:
        raise ValueError(
            f"{where} triangulator has unknown setting(s) {unknown}; expected some of "
            f"{list(_TRIANGULATOR_PARAMS)}."
        )
    constraints = OrthogonalTriangulator._parameter_constraints
    for key, value in stored.items():
        # JSON's true is a number to the constraints (bool is an int): refuse it for a number.
        if isinstance(value, bool) and "boolean" not in constraints[key]:
            raise ValueError(
                f"{where} triangulator.{key} must be {_a_number(constraints[key], 'null')}, "
                f"got bool {json.dumps(value)}."
            )
    try:
        validate_parameter_constraints(
            {k: constraints[k] for k in stored},
            stored,
            caller_name=f"{where} triangulator",
        )
    except InvalidParameterError as exc:
        raise ValueError(str(exc)) from exc


def _floats(a):
    """A numpy array as nested lists of Python floats (NaN as None, which JSON can hold)."""
    arr = np.asarray(a, dtype=float)
    out = arr.tolist()
    if np.isnan(arr).any():

        def clean(x):
            if isinstance(x, list):
                return [clean(v) for v in x]
            return None if math.isnan(x) else x

        out = clean(out)
    return out


def _table(value, where):
    if not isinstance(value, dict):
        raise ValueError(
            f"{where} must be a JSON object ({{...}}), got {type(value).__name__} {short(value)}."
        )
    return value


def _unfreeze(calibrator):
    from sklearn.frozen import FrozenEstimator

    return calibrator.estimator if isinstance(calibrator, FrozenEstimator) else calibrator


def _position_to_json(position):
    from sklift.cameras import Camera

    if position is None:
        return None
    if isinstance(position, Camera):
        return {"camera": position.to_dict()}
    return {"position": _floats(np.ravel(position))}


def _position_from_json(value, where):
    if value is None:
        return None
    if isinstance(value, dict) and "camera" in value:
        return _camera(value["camera"], where)
    if isinstance(value, dict) and "position" in value:
        return number_array(value["position"], f"{where}.position", 1, finite=True)
    raise ValueError(f"{where} must be null, {{'camera': ...}} or {{'position': [x, y]}}.")


def _camera(d, where):
    from sklift.cameras import Camera

    if not isinstance(d, dict):
        raise ValueError(
            f"{where} must be a camera object (name, K, dist, R, t, size), got {short(d)}."
        )
    try:
        camera = Camera.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where} is not a camera (name, K, dist, R, t, size): {exc}") from exc
    check_focal_lengths(camera.K, f"{where} (camera {camera.name!r}) K")
    return camera


def _calibrator_to_json(name, calibrator):
    from sklift.cameras import HeightCalibrator

    model = _unfreeze(calibrator)
    if not isinstance(model, HeightCalibrator):
        raise ValueError(
            f"The height calibrator of camera {name!r} is a {type(model).__name__}; the JSON "
            "calibration file holds sklift's HeightCalibrator polynomials only (save other "
            "models with joblib)."
        )
    d = model.to_dict()
    for key in ("mean", "scale", "coef", "residuals_mm"):
        d[key] = _floats(d[key])  # NaN as null
    return d


# The keys of a height calibration; a message of HeightCalibrator.from_dict that starts with one
# is about that key, and gets the file's path to it in front.
_CALIBRATOR_KEYS = (
    "degree",
    "distance",
    "camera_position",
    "mean",
    "scale",
    "powers",
    "coef",
    "rank",
    "rmse_mm",
    "residuals_mm",
)


def _calibrator_from_json(name, d, where):
    from sklearn.frozen import FrozenEstimator

    from sklift.cameras import HeightCalibrator

    _table(d, where)
    # The camera is checked here (its focal lengths, with the file's path in the message).
    position = _position_from_json(d.get("camera_position"), f"{where}.camera_position")
    try:
        model = HeightCalibrator.from_dict({**d, "camera_position": position})
    except ValueError as exc:
        text = str(exc)
        sep = "." if text.split(" ", 1)[0].rstrip(":") in _CALIBRATOR_KEYS else " "
        raise ValueError(f"{where}{sep}{text}") from None
    return FrozenEstimator(model)


def write_orthogonal_calibration(triangulator, path, *, metadata=None, force=True):
    """Write the calibration of an orthogonal triangulator as sklift's JSON calibration file.

    Writes the floor homography, one height polynomial per side camera, the bottom camera (for
    the parallax correction) and the triangulator's thresholds, fill settings and bottom-view
    outlier tests (``side_tolerance``, ``max_speed``); see the module notes for the layout.
    The settings are checked first, and the file is written to a temporary name and renamed,
    so an invalid setting or an interrupted write leaves no file.

    Parameters
    ----------
    triangulator : OrthogonalTriangulator
        Fitted or not; its ``floor_map`` must be a :class:`~sklift.cameras.FloorHomography` and
        its ``height_calibrators`` fitted :class:`~sklift.cameras.HeightCalibrator` (wrapped in
        :class:`~sklearn.frozen.FrozenEstimator` or not).
    path : str or path-like
        The output file (``.json`` by convention).
    metadata : dict, default=None
        JSON-serialisable notes to keep in the file (marker heights, residual report, ...).
    force : bool, default=True
        Overwrite an existing file; if False, raise ``FileExistsError`` instead.

    Returns
    -------
    path : str
        The file written.

    Raises
    ------
    ValueError
        If the floor map or a calibrator is of a kind the file cannot hold, a setting is
        invalid (``side_tolerance=-1``, ...), or ``metadata`` is not JSON-serialisable.

    See Also
    --------
    read_orthogonal_calibration : Read it back as a triangulator.
    sklift.triangulation.OrthogonalTriangulator.from_calibration : Calibrate from a cylinder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from sklift.datasets import simulate_calibration_session
    >>> from sklift.io import read_orthogonal_calibration, write_orthogonal_calibration
    >>> from sklift.triangulation import OrthogonalTriangulator
    >>> tri = OrthogonalTriangulator.from_calibration(simulate_calibration_session(random_state=0))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "calibration.json"
    >>> _ = write_orthogonal_calibration(tri, path, metadata={"heights_mm": [10, 40, 70]})
    >>> back = read_orthogonal_calibration(path)
    >>> sorted(back.height_calibrators)
    ['side1', 'side2', 'side3', 'side4']
    """
    import sklift
    from sklift.cameras import Camera, FloorHomography
    from sklift.triangulation import OrthogonalTriangulator

    if not isinstance(triangulator, OrthogonalTriangulator):
        raise ValueError(
            "write_orthogonal_calibration expects an OrthogonalTriangulator, got "
            f"{type(triangulator).__name__}."
        )
    floor = triangulator.floor_map
    if not isinstance(floor, FloorHomography):
        raise ValueError(
            f"The triangulator's floor_map is a {type(floor).__name__}; the JSON calibration "
            "file holds a FloorHomography only."
        )
    calibrators = triangulator.height_calibrators
    if not isinstance(calibrators, dict) or not calibrators:
        raise ValueError("The triangulator has no height calibrators to write.")
    bottom_camera = triangulator.bottom_camera
    if bottom_camera is None:
        bottom = None
    elif isinstance(bottom_camera, Camera):
        bottom = {"camera": bottom_camera.to_dict()}
    else:
        bottom = {"center": _floats(np.ravel(bottom_camera))}
    data = {
        "format": FORMAT,
        "version": VERSION,
        "sklift_version": sklift.__version__,
        "bottom": str(triangulator.bottom),
        "floor_map": {
            "H": _floats(floor.H),
            "rmse_mm": floor.rmse,
            "camera": None if floor.camera is None else floor.camera.to_dict(),
        },
        "bottom_camera": bottom,
        "height_calibrators": {
            str(name): _calibrator_to_json(name, cal) for name, cal in calibrators.items()
        },
        "triangulator": _settings_to_json(triangulator),
        "metadata": {} if metadata is None else metadata,
    }
    try:
        text = json.dumps(data, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"The calibration (or its metadata) is not JSON-serialisable: {exc}"
        ) from exc
    path = Path(os.fspath(path))
    with atomic_write(path, force=force) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    return str(path)


@validate_params(
    {"path": [str, os.PathLike], "return_metadata": ["boolean"]},
    prefer_skip_nested_validation=True,
)
def read_orthogonal_calibration(path, *, return_metadata=False, **params):
    """Read sklift's JSON calibration file into an orthogonal triangulator.

    Parameters
    ----------
    path : str or path-like
        A file written by :func:`write_orthogonal_calibration` (or ``sklift calibrate
        cylinder``).
    return_metadata : bool, default=False
        Also return the file's ``metadata`` dict.
    **params
        Parameters of the triangulator that override those in the file (e.g. ``keypoints=``,
        ``likelihood_threshold=`` or ``side_tolerance=None``).

    Returns
    -------
    triangulator : OrthogonalTriangulator
        Not fitted (``fit`` checks detections against the calibration); its height calibrators
        are wrapped in :class:`~sklearn.frozen.FrozenEstimator`, so clones keep them.  Its
        settings are the file's ``triangulator`` ones; a setting the file lacks (such as
        ``side_tolerance`` and ``max_speed`` in a file from an older sklift) has the
        triangulator's default.
    metadata : dict
        Only with ``return_metadata``.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it is empty, not text or not JSON, not an sklift orthogonal calibration, written by
        a newer sklift, or a value is of the wrong type or out of range: ``version`` not an
        integer, a table (``triangulator``, a height calibrator) not an object, ``degree`` not
        an integer >= 1, a polynomial ``scale`` not positive, NaN or inf in ``H``, ``mean``,
        ``scale`` or ``coef``, a camera's focal length not positive, an unknown or invalid
        ``triangulator`` setting (``side_tolerance``, ``max_speed`` not a positive number
        nor null, a number given as ``true`` or ``"5"``).  The message names the file and
        the key.

    See Also
    --------
    write_orthogonal_calibration : Write one.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from sklift.datasets import simulate_calibration_session, simulate_session
    >>> from sklift.io import read_orthogonal_calibration, write_orthogonal_calibration
    >>> from sklift.triangulation import OrthogonalTriangulator
    >>> tri = OrthogonalTriangulator.from_calibration(simulate_calibration_session(random_state=0))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "calibration.json"
    >>> _ = write_orthogonal_calibration(tri, path)
    >>> detections = simulate_session(n_frames=50, random_state=0).detections
    >>> back = read_orthogonal_calibration(path)
    >>> bool((back.fit_transform(detections) == tri.fit_transform(detections)).all())
    True
    """
    from sklift.cameras import FloorHomography
    from sklift.triangulation import OrthogonalTriangulator

    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(f"Calibration file not found: {str(path)!r}.")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{str(path)!r} is not an sklift calibration file (JSON): it is not text ({exc})."
        ) from exc
    if not text.strip():
        raise ValueError(f"{str(path)!r} is not an sklift calibration file (JSON): it is empty.")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{str(path)!r} is not an sklift calibration file (JSON): {exc}. A DLT calibration "
            "is an anipose TOML file instead."
        ) from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ValueError(
            f'{str(path)!r} is not an sklift orthogonal calibration: expected "format": '
            f"{FORMAT!r}, got {got!r}."
        )
    version = data.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(
            f'{str(path)!r}: "version" must be an integer >= 1 (e.g. 1, not "1"), got '
            f"{type(version).__name__} {version!r}."
        )
    if version > VERSION:
        raise ValueError(
            f"{str(path)!r} has calibration format version {version!r}; this sklift reads "
            f"version {VERSION} or older. Upgrade sklift."
        )
    missing = [k for k in ("bottom", "floor_map", "height_calibrators") if k not in data]
    if missing:
        raise ValueError(f"{str(path)!r} lacks {missing}.")
    where = str(path)
    if not isinstance(data["bottom"], str) or not data["bottom"]:
        raise ValueError(
            f"{where}: bottom must be the bottom camera's name, got {data['bottom']!r}."
        )
    fm = _table(data["floor_map"], f"{where} floor_map")
    if "H" not in fm:
        raise ValueError(f"{where}: floor_map must hold the homography 'H'.")
    floor_camera = None if fm.get("camera") is None else _camera(fm["camera"], f"{where} floor_map")
    rmse = fm.get("rmse_mm")
    if rmse is not None and (isinstance(rmse, bool) or not isinstance(rmse, numbers.Real)):
        raise ValueError(f"{where} floor_map.rmse_mm must be a number or null, got {rmse!r}.")
    try:
        floor = FloorHomography(
            number_array(fm["H"], f"{where} floor_map.H", 2, finite=True),
            camera=floor_camera,
            rmse=rmse,
        )
    except ValueError as exc:
        if str(exc).startswith(where):
            raise
        raise ValueError(f"{where} floor_map.H: {exc}") from exc
    cals = data["height_calibrators"]
    if not isinstance(cals, dict) or not cals:
        raise ValueError(f"{where}: height_calibrators must be a non-empty table per side camera.")
    calibrators = {
        str(name): _calibrator_from_json(name, d, f"{where} height_calibrators.{name}")
        for name, d in cals.items()
    }
    bc = data.get("bottom_camera")
    if bc is None:
        bottom_camera = None
    elif isinstance(bc, dict) and "camera" in bc:
        bottom_camera = _camera(bc["camera"], f"{where} bottom_camera")
    elif isinstance(bc, dict) and "center" in bc:
        bottom_camera = number_array(bc["center"], f"{where} bottom_camera.center", 1, finite=True)
    else:
        raise ValueError(
            f"{where}: bottom_camera must be null, {{'camera': ...}} or {{'center': ...}}."
        )
    stored = data.get("triangulator")
    stored = {} if stored is None else _table(stored, f"{where} triangulator")
    _check_settings(stored, where)
    metadata = data.get("metadata")
    if metadata is not None:
        _table(metadata, f"{where} metadata")
    settings = {**stored, **params}
    tri = OrthogonalTriangulator(
        floor,
        calibrators,
        bottom=data["bottom"],
        bottom_camera=bottom_camera,
        **settings,
    )
    if return_metadata:
        return tri, dict(metadata or {})
    return tri
