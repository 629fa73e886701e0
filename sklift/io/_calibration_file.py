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
                       "span": 5, "max_gap": null, "parallax_correction": false},
      "metadata": {...}
    }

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
import os
from pathlib import Path

import numpy as np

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
)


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


def _nan(value):
    """JSON's None (a NaN written by :func:`_floats`) back to NaN, in nested lists."""
    if isinstance(value, list):
        return [_nan(v) for v in value]
    return np.nan if value is None else value


def _array(value, where, ndim):
    try:
        arr = np.array(_nan(value), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where} must be an array of numbers, got {value!r}.") from exc
    if arr.ndim != ndim:
        raise ValueError(f"{where} must be a {ndim}-D array, got shape {arr.shape}.")
    return arr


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
        return _array(value["position"], f"{where}.position", 1)
    raise ValueError(f"{where} must be null, {{'camera': ...}} or {{'position': [x, y]}}.")


def _camera(d, where):
    from sklift.cameras import Camera

    try:
        return Camera.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where} is not a camera (name, K, dist, R, t, size): {exc}") from exc


def _calibrator_to_json(name, calibrator):
    from sklearn.utils.validation import check_is_fitted

    from sklift.cameras import HeightCalibrator

    model = _unfreeze(calibrator)
    if not isinstance(model, HeightCalibrator):
        raise ValueError(
            f"The height calibrator of camera {name!r} is a {type(model).__name__}; the JSON "
            "calibration file holds sklift's HeightCalibrator polynomials only (save other "
            "models with joblib)."
        )
    check_is_fitted(model)
    return {
        "degree": int(model.degree),
        "distance": str(model.distance),
        "camera_position": _position_to_json(model.camera_position),
        "mean": _floats(model.mean_),
        "scale": _floats(model.scale_),
        "powers": np.asarray(model.powers_, dtype=int).tolist(),
        "coef": _floats(model.coef_),
        "rank": int(model.rank_),
        "rmse_mm": float(model.rmse_),
        "residuals_mm": _floats(model.residuals_),
    }


def _calibrator_from_json(name, d, where):
    from sklearn.frozen import FrozenEstimator

    from sklift.cameras import HeightCalibrator

    missing = [k for k in ("degree", "distance", "mean", "scale", "powers", "coef") if k not in d]
    if missing:
        raise ValueError(f"{where} lacks {missing}.")
    model = HeightCalibrator(
        degree=int(d["degree"]),
        distance=str(d["distance"]),
        camera_position=_position_from_json(d.get("camera_position"), f"{where}.camera_position"),
    )
    mean = _array(d["mean"], f"{where}.mean", 1)
    scale = _array(d["scale"], f"{where}.scale", 1)
    powers = np.asarray(_array(d["powers"], f"{where}.powers", 2), dtype=int)
    coef = _array(d["coef"], f"{where}.coef", 1)
    n_inputs = 2 if model.distance == "camera_distance" else mean.size
    if not (
        mean.size == scale.size == powers.shape[1] == n_inputs and powers.shape[0] == coef.size
    ):
        raise ValueError(
            f"{where}: inconsistent polynomial (mean {mean.shape}, scale {scale.shape}, powers "
            f"{powers.shape}, coef {coef.shape})."
        )
    if model.distance == "camera_distance" and model.camera_position is None:
        raise ValueError(f"{where}: distance 'camera_distance' needs camera_position.")
    model.mean_, model.scale_, model.powers_, model.coef_ = mean, scale, powers, coef
    model.rank_ = int(d.get("rank", coef.size))
    model.residuals_ = np.asarray(_nan(d.get("residuals_mm", [])), dtype=float)
    model.rmse_ = float(d.get("rmse_mm", math.nan))
    model.n_features_in_ = 3 if model.distance == "camera_distance" else int(mean.size)
    return FrozenEstimator(model)


def write_orthogonal_calibration(triangulator, path, *, metadata=None, force=True):
    """Write the calibration of an orthogonal triangulator as sklift's JSON calibration file.

    Writes the floor homography, one height polynomial per side camera, the bottom camera (for
    the parallax correction) and the triangulator's thresholds and fill settings; see the
    module notes for the layout.  The file is written to a temporary name and renamed, so an
    interrupted write leaves no partial file.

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
        If the floor map or a calibrator is of a kind the file cannot hold, or ``metadata`` is
        not JSON-serialisable.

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
        "triangulator": {k: getattr(triangulator, k) for k in _TRIANGULATOR_PARAMS},
        "metadata": {} if metadata is None else metadata,
    }
    try:
        text = json.dumps(data, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"The calibration (or its metadata) is not JSON-serialisable: {exc}"
        ) from exc
    path = Path(os.fspath(path))
    if not force and path.exists():
        raise FileExistsError(f"{str(path)!r} exists; pass force=True to overwrite it.")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return str(path)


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
        Parameters of the triangulator that override those in the file (e.g. ``keypoints=``
        or ``likelihood_threshold=``).

    Returns
    -------
    triangulator : OrthogonalTriangulator
        Not fitted (``fit`` checks detections against the calibration); its height calibrators
        are wrapped in :class:`~sklearn.frozen.FrozenEstimator`, so clones keep them.
    metadata : dict
        Only with ``return_metadata``.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it is not JSON, not an sklift orthogonal calibration, written by a newer sklift, or
        inconsistent.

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
    if not path.exists():
        raise FileNotFoundError(f"Calibration file not found: {str(path)!r}.")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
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
    if not isinstance(version, int) or version > VERSION:
        raise ValueError(
            f"{str(path)!r} has calibration format version {version!r}; this sklift reads "
            f"version {VERSION} or older. Upgrade sklift."
        )
    missing = [k for k in ("bottom", "floor_map", "height_calibrators") if k not in data]
    if missing:
        raise ValueError(f"{str(path)!r} lacks {missing}.")
    where = str(path)
    fm = data["floor_map"]
    if not isinstance(fm, dict) or "H" not in fm:
        raise ValueError(f"{where}: floor_map must hold the homography 'H'.")
    floor_camera = None if fm.get("camera") is None else _camera(fm["camera"], f"{where} floor_map")
    floor = FloorHomography(
        _array(fm["H"], f"{where} floor_map.H", 2), camera=floor_camera, rmse=fm.get("rmse_mm")
    )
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
        bottom_camera = _array(bc["center"], f"{where} bottom_camera.center", 1)
    else:
        raise ValueError(
            f"{where}: bottom_camera must be null, {{'camera': ...}} or {{'center': ...}}."
        )
    settings = {k: v for k, v in data.get("triangulator", {}).items() if k in _TRIANGULATOR_PARAMS}
    settings.update(params)
    tri = OrthogonalTriangulator(
        floor,
        calibrators,
        bottom=str(data["bottom"]),
        bottom_camera=bottom_camera,
        **settings,
    )
    if return_metadata:
        return tri, dict(data.get("metadata") or {})
    return tri
