"""Interop with the movement package: its xarray poses Dataset to and from sklift's DataFrames.

movement (neuroinformatics-unit) is not a dependency: only ``xarray`` is needed, imported when a
function runs.  A movement poses Dataset has the data variables ``position`` (dims ``time, space,
keypoint, individual``) and ``confidence`` (``time, keypoint, individual``); movement before 0.17
(0.15 and 0.16 are the last releases for Python 3.11) called the last two dims ``keypoints`` and
``individuals``, and its savers fail on the singular names.  :func:`to_movement` follows the
installed movement (read from its package metadata, without importing it).
"""

from __future__ import annotations

import numbers
import re
from importlib import metadata

import numpy as np
import pandas as pd

from sklift.utils._guards import check_coordinate_bound, check_numeric_cells
from sklift.utils._validation import parse_feature_names, to_pose_array

__all__ = ["from_movement", "to_movement"]

_DIMS = {
    "singular": ("keypoint", "individual"),
    "plural": ("keypoints", "individuals"),
}
_SPACE = ("x", "y", "z")
_ALLOWED_COORDS = ("x", "y", "z", "likelihood")
# movement's source_software -> what the confidence means (attrs["source"] of sklift's readers)
_SOURCES = {"sleap": "sleap", "deeplabcut": "deeplabcut", "lightningpose": "deeplabcut"}


def installed_movement_dims():
    """``"plural"`` for an installed movement before 0.17, else ``"singular"``.

    Without movement (or with a version that cannot be parsed) the dims are movement 0.17's.
    """
    try:
        version = metadata.version("movement")
    except metadata.PackageNotFoundError:
        return "singular"
    match = re.match(r"(\d+)\.(\d+)", version)
    if match is None:
        return "singular"
    major, minor = int(match.group(1)), int(match.group(2))
    return "plural" if (major, minor) < (0, 17) else "singular"


def _import_xarray():
    try:
        import xarray
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "movement interop needs the 'xarray' package: pip install xarray."
        ) from exc
    return xarray


def _check_fps(fps):
    if fps is None:
        return None
    if (
        isinstance(fps, bool)
        or not isinstance(fps, numbers.Real)
        or not np.isfinite(fps)
        or fps <= 0
    ):
        raise ValueError(
            f"fps must be a positive number of frames per second or None, got {fps!r}."
        )
    return float(fps)


def _from_frame(df):
    """(values (n_frames, n_individuals, n_keypoints, n_coords), individuals, keypoints, coords)."""
    cols = df.columns
    if not isinstance(cols, pd.MultiIndex):
        keypoints, coords = parse_feature_names(cols)
        individuals = [None]
        split = [tuple(n.rsplit("_", 1)) for n in map(str, cols)]
        df = df.set_axis(pd.MultiIndex.from_tuples(split), axis=1)
    elif cols.nlevels in (2, 3):
        if cols.nlevels == 3 and cols.names[0] == "camera":
            raise ValueError(
                "movement has no camera dimension: pass one camera's detections, e.g. "
                "detections['bottom'], or 3D poses."
            )
        cols = cols.remove_unused_levels()
        individuals = list(dict.fromkeys(cols.get_level_values(0))) if cols.nlevels == 3 else [None]
        keypoints = list(dict.fromkeys(cols.get_level_values(-2)))
        coords = list(dict.fromkeys(cols.get_level_values(-1)))
    else:
        raise ValueError(
            "Expected a DataFrame with column MultiIndex (keypoint, coord) or (individual, "
            f"keypoint, coord), or flat columns 'keypoint_coord'; got {cols.nlevels} column "
            f"levels {list(cols.names)}."
        )
    coords = [str(c) for c in coords]
    unknown = [c for c in coords if c not in _ALLOWED_COORDS]
    if unknown or not {"x", "y"} <= set(coords):
        raise ValueError(
            f"Expected coords 'x', 'y', optionally 'z' and 'likelihood'; got {coords}."
        )
    if df.columns.duplicated().any():
        dup = df.columns[df.columns.duplicated()].tolist()
        raise ValueError(f"The DataFrame has duplicate columns {dup[:5]}.")
    space = [c for c in _SPACE if c in coords]
    coords = space + (["likelihood"] if "likelihood" in coords else [])
    if individuals == [None]:
        full = pd.MultiIndex.from_product([keypoints, coords])
    else:
        full = pd.MultiIndex.from_product([individuals, keypoints, coords])
    present = set(df.columns)
    absent = [c for c in full if c not in present]
    if absent:
        raise ValueError(
            "Every keypoint (of every individual) needs every coordinate; missing columns "
            f"{absent[:5]}{' ...' if len(absent) > 5 else ''}."
        )
    picked = check_numeric_cells(df.reindex(columns=full), what="to_movement: poses")
    try:
        values = np.array(picked.to_numpy(dtype=float), dtype=float, copy=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Expected numeric pose values: {exc}") from exc
    values = values.reshape(len(df), len(individuals), len(keypoints), len(coords))
    return values, individuals, [str(k) for k in keypoints], coords


def to_movement(
    poses,
    *,
    keypoints=None,
    individual=None,
    fps=None,
    source_software="sklift",
    dims="auto",
):
    """Make a movement poses Dataset from detections or poses.

    Parameters
    ----------
    poses : DataFrame or array-like of shape (n_frames, n_keypoints * n_dims) or \
(n_frames, n_keypoints, n_dims)
        One of: a DataFrame with column MultiIndex ``(keypoint, coord)`` (one camera's
        detections from :func:`read_dlc` or :func:`read_sleap`, coords ``x, y, likelihood``,
        or 3D poses, coords ``x, y, z``) or ``(individual, keypoint, coord)``; a DataFrame
        with flat columns ``nose_x, nose_y, nose_z, ...`` (what sklift estimators give with
        ``set_output(transform="pandas")``); or a pose array, flat keypoint-major or 3D, with
        ``n_dims`` 2 or 3.  A ``likelihood`` coord becomes ``confidence``.
    keypoints : sequence of str, default=None
        Keypoint names of an array input (required for a flat array; default ``keypoint_0``,
        ... for a 3D array).  Not used with a DataFrame.
    individual : str, default=None
        The name of the one individual of a single-animal input (default ``"id_0"``, as
        movement names it).
    fps : float, default=None
        Frames per second.  With it, ``time`` is in seconds; without, in frames.
    source_software : str, default="sklift"
        The Dataset's ``source_software`` attribute.
    dims : {"auto", "singular", "plural"}, default="auto"
        Dimension names: ``keypoint, individual`` (movement >= 0.17) or ``keypoints,
        individuals`` (movement 0.15 and 0.16, whose ``save_poses`` needs them).  ``"auto"``
        follows the installed movement, and movement 0.17's names without movement.

    Returns
    -------
    ds : xarray.Dataset
        Data variables ``position`` (dims ``time, space, keypoint, individual``, float64) and
        ``confidence`` (``time, keypoint, individual``; NaN without likelihood); coords
        ``time`` (a DataFrame's integer index as frame numbers, divided by ``fps`` if
        given), ``space`` (``["x", "y"]`` or ``["x", "y", "z"]``), keypoint and individual
        names; attrs ``source_software``, ``ds_type="poses"``, ``fps`` (only when given),
        ``time_unit`` (``"frames"`` or ``"seconds"``) and ``source_file`` when the DataFrame's
        ``attrs["path"]`` names one file (as :func:`read_detections` sets it).

    Raises
    ------
    ImportError
        If xarray is not installed.
    ValueError
        If the input is not one of the layouts above, e.g. multi-view detections, a cell
        holds text (naming the column and row), or a coordinate is inf or lies beyond
        :data:`sklift.utils.COORDINATE_BOUND` (1e6 mm or px; naming the frame, keypoint
        and coordinate).

    See Also
    --------
    from_movement : The inverse conversion.
    read_sleap, read_dlc : Detections to convert.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.io import to_movement
    >>> ds = to_movement(
    ...     np.zeros((10, 2 * 3)), keypoints=["nose", "tailbase"], fps=50, dims="singular"
    ... )
    >>> dict(ds.position.sizes)
    {'time': 10, 'space': 3, 'keypoint': 2, 'individual': 1}
    >>> ds.attrs["time_unit"], ds.attrs["ds_type"]
    ('seconds', 'poses')
    """
    xr = _import_xarray()
    if dims == "auto":
        dims = installed_movement_dims()
    if dims not in _DIMS:
        raise ValueError(f"dims must be 'auto', 'singular' or 'plural', got {dims!r}.")
    kp_dim, ind_dim = _DIMS[dims]
    fps = _check_fps(fps)
    if source_software is not None and not isinstance(source_software, str):
        raise ValueError(f"source_software must be a str or None, got {source_software!r}.")

    attrs_in = {}
    if isinstance(poses, pd.DataFrame):
        if keypoints is not None:
            raise ValueError(
                "keypoints= names the keypoints of an array; a DataFrame carries its own."
            )
        values, individuals, kps, coords = _from_frame(poses)
        index = poses.index
        frames = (
            np.asarray(index, dtype=np.int64)
            if pd.api.types.is_integer_dtype(index)
            else np.arange(len(poses), dtype=np.int64)
        )
        attrs_in = poses.attrs
    else:
        X = np.asarray(poses)
        if X.dtype.kind not in "biuf":
            raise ValueError(f"Expected a numeric pose array, got dtype {X.dtype}.")
        if X.ndim == 3:
            n_dims = X.shape[2]
        elif X.ndim == 2:
            if keypoints is None:
                raise ValueError(
                    "A flat pose array (n_frames, n_keypoints * n_dims) needs keypoints= to "
                    "tell n_dims; or pass an array (n_frames, n_keypoints, n_dims)."
                )
            n_dims = X.shape[1] // max(len(keypoints), 1)
            if n_dims * len(keypoints) != X.shape[1]:
                raise ValueError(
                    f"A flat pose array with {X.shape[1]} columns does not hold "
                    f"{len(keypoints)} keypoints of 2 or 3 coordinates."
                )
        else:
            raise ValueError(
                "Expected poses of shape (n_frames, n_keypoints * n_dims) or (n_frames, "
                f"n_keypoints, n_dims), got an array of shape {X.shape}."
            )
        if n_dims not in (2, 3):
            raise ValueError(f"movement holds 2D or 3D positions; got {n_dims} coordinates.")
        P = to_pose_array(X, n_dims).astype(float)  # astype copies
        n_kp = P.shape[1]
        kps = [f"keypoint_{i}" for i in range(n_kp)] if keypoints is None else list(keypoints)
        kps = [str(k) for k in kps]
        if len(kps) != n_kp:
            raise ValueError(f"Got {len(kps)} keypoint names for poses with {n_kp} keypoints.")
        values, individuals, coords = P[:, None], [None], list(_SPACE[:n_dims])
        frames = np.arange(len(P), dtype=np.int64)
    if len(set(kps)) != len(kps):
        raise ValueError(f"Keypoint names must be unique, got {kps}.")

    if individuals == [None]:
        individuals = ["id_0" if individual is None else str(individual)]
    elif individual is not None:
        raise ValueError(
            f"individual={individual!r} names the one animal of a single-animal input; this "
            f"input has individuals {individuals}."
        )
    else:
        individuals = [str(i) for i in individuals]

    n_space = sum(c in _SPACE for c in coords)
    _check_positions(
        values[..., :n_space], individuals, kps, coords[:n_space], frames, "to_movement: poses"
    )
    # (n_frames, n_individuals, n_keypoints, n_coords) -> movement's axis order
    position = values[..., :n_space].transpose(0, 3, 2, 1)
    if "likelihood" in coords:
        confidence = values[..., n_space].transpose(0, 2, 1)
    else:
        confidence = np.full(position.shape[:1] + position.shape[2:], np.nan)

    attrs = {"source_software": source_software, "ds_type": "poses"}
    if fps is None:
        time, attrs["time_unit"] = frames, "frames"
    else:
        time = frames / fps
        attrs["fps"] = fps
        attrs["time_unit"] = "seconds"
    source = attrs_in.get("path") if isinstance(attrs_in, dict) else None
    if isinstance(source, str):
        attrs["source_file"] = source
    return xr.Dataset(
        data_vars={
            "position": (("time", "space", kp_dim, ind_dim), np.ascontiguousarray(position)),
            "confidence": (("time", kp_dim, ind_dim), np.ascontiguousarray(confidence)),
        },
        coords={
            "time": time,
            "space": list(_SPACE[:n_space]),
            kp_dim: kps,
            ind_dim: individuals,
        },
        attrs=attrs,
    )


def _check_positions(position, individuals, keypoints, space, frames, what):
    """Refuse an inf position or one beyond the plausible bound, naming where it is.

    ``position`` is ``(n_frames, n_individuals, n_keypoints, n_space)``; a column is named
    ``keypoint_coord`` (``individual/keypoint_coord`` with several individuals).
    """
    prefix = [""] if len(individuals) == 1 else [f"{i}/" for i in individuals]
    columns = [f"{p}{k}_{c}" for p in prefix for k in keypoints for c in space]
    flat = position.reshape(len(position), -1)
    if np.isinf(flat).any():
        row, col = (int(i) for i in np.argwhere(np.isinf(flat))[0])
        raise ValueError(
            f"{what} holds {flat[row, col]:g} at row {row} (frame {frames[row]}), "
            f"column {columns[col]}; a missing point is NaN."
        )
    check_coordinate_bound(flat, what=what, columns=columns, index=frames)


def _dim_names(ds):
    present = set(ds.dims)
    found = {}
    for role, (single, plural) in {
        "keypoint": ("keypoint", "keypoints"),
        "individual": ("individual", "individuals"),
    }.items():
        has = [d for d in (single, plural) if d in present]
        if len(has) != 1:
            raise ValueError(
                f"Expected a movement poses Dataset with a {single!r} (movement >= 0.17) or "
                f"{plural!r} (older) dimension; got dims {sorted(map(str, present))}."
            )
        found[role] = has[0]
    return found["keypoint"], found["individual"]


def from_movement(ds, *, individual=None):
    """Turn a movement poses Dataset into sklift's DeepLabCut-style DataFrame.

    Parameters
    ----------
    ds : xarray.Dataset
        A movement poses Dataset: ``position`` with dims ``time, space, keypoint,
        individual`` (or the older ``keypoints, individuals``), optionally ``confidence``
        with dims ``time, keypoint, individual``.
    individual : str, default=None
        The individual to keep.  With None, a Dataset of one individual gives ``(keypoint,
        coord)`` columns and one of several ``(individual, keypoint, coord)``.

    Returns
    -------
    poses : DataFrame
        Columns MultiIndex ``(keypoint, coord)`` (or ``(individual, keypoint, coord)``),
        coords ``x, y, likelihood`` for 2D (likelihood from ``confidence``, NaN where it has
        none), ``x, y, z`` for 3D (with ``likelihood`` too when ``confidence`` holds any
        value).  float64, rows in ``time`` order; the index is the frame number (``time``
        times ``fps`` for a Dataset in seconds).  ``attrs`` holds ``scorer`` (the
        ``source_software``), ``source`` (what the likelihood means, as
        :func:`read_detections` gives it: ``"sleap"`` or ``"deeplabcut"`` for a Dataset that
        movement loaded from SLEAP, DeepLabCut or LightningPose files, otherwise
        ``"movement"``), ``path`` (the ``source_file``, or None) and ``fps``.

    Raises
    ------
    ValueError
        If ``ds`` is not a movement poses Dataset, the individual is unknown, or a position
        is inf or beyond :data:`sklift.utils.COORDINATE_BOUND` (naming the frame, keypoint
        and coordinate).

    See Also
    --------
    to_movement : The inverse conversion.
    write_dlc : Write the result as DeepLabCut files.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.io import from_movement, to_movement
    >>> ds = to_movement(np.ones((4, 2, 2)), keypoints=["nose", "tailbase"])
    >>> df = from_movement(ds)
    >>> df.columns.tolist()[:3]
    [('nose', 'x'), ('nose', 'y'), ('nose', 'likelihood')]
    >>> df.shape
    (4, 6)
    """
    xr = _import_xarray()
    if not isinstance(ds, xr.Dataset):
        raise ValueError(f"Expected a movement poses xarray.Dataset, got {type(ds).__name__}.")
    if "position" not in ds.data_vars:
        raise ValueError(
            "Expected a movement poses Dataset with a 'position' data variable; got "
            f"{sorted(map(str, ds.data_vars))}."
        )
    kp_dim, ind_dim = _dim_names(ds)
    pos = ds["position"]
    expected = {"time", "space", kp_dim, ind_dim}
    if set(pos.dims) != expected:
        raise ValueError(f"Expected 'position' with dims {sorted(expected)}, got {list(pos.dims)}.")
    space = [str(s) for s in ds["space"].values] if "space" in ds.coords else None
    if space not in (["x", "y"], ["x", "y", "z"]):
        raise ValueError(f"Expected 'space' coords ['x', 'y'] or ['x', 'y', 'z'], got {space}.")
    individuals = [str(i) for i in ds[ind_dim].values]
    keypoints = [str(k) for k in ds[kp_dim].values]
    if individual is not None:
        if str(individual) not in individuals:
            raise ValueError(
                f"Individual {individual!r} is not in the Dataset, which has {individuals}."
            )
        keep = [individuals.index(str(individual))]
    else:
        keep = list(range(len(individuals)))

    position = np.asarray(pos.transpose("time", ind_dim, kp_dim, "space").values, dtype=float)
    if "confidence" in ds.data_vars:
        conf = ds["confidence"]
        if set(conf.dims) != {"time", kp_dim, ind_dim}:
            raise ValueError(
                f"Expected 'confidence' with dims ['time', {kp_dim!r}, {ind_dim!r}], got "
                f"{list(conf.dims)}."
            )
        confidence = np.asarray(conf.transpose("time", ind_dim, kp_dim).values, dtype=float)
    else:
        confidence = np.full(position.shape[:-1], np.nan)
    position, confidence = position[:, keep], confidence[:, keep]
    n_frames = position.shape[0]
    _check_positions(
        position,
        [individuals[i] for i in keep],
        keypoints,
        space,
        np.asarray(ds["time"].values),
        "from_movement: the Dataset's 'position'",
    )

    coords = list(space)
    parts = [position]
    if len(space) == 2 or np.isfinite(confidence).any():
        coords.append("likelihood")
        parts.append(confidence[..., None])
    values = np.concatenate(parts, axis=-1)

    fps = ds.attrs.get("fps")
    time = np.asarray(ds["time"].values)
    if ds.attrs.get("time_unit") == "seconds" and fps:
        frames = np.rint(time.astype(float) * float(fps)).astype(np.int64)
    elif time.dtype.kind in "iu":
        frames = time.astype(np.int64)
    else:
        frames = None
    if frames is None or np.array_equal(frames, np.arange(n_frames)):
        index = pd.RangeIndex(n_frames)
    else:
        index = pd.Index(frames)

    if individual is not None or len(individuals) == 1:
        columns = pd.MultiIndex.from_product([keypoints, coords], names=["keypoint", "coord"])
        values = values[:, 0]
    else:
        columns = pd.MultiIndex.from_product(
            [individuals, keypoints, coords], names=["individual", "keypoint", "coord"]
        )
    df = pd.DataFrame(values.reshape(n_frames, -1), index=index, columns=columns)
    software = ds.attrs.get("source_software") or "movement"
    df.attrs = {
        "scorer": software,
        "source": _SOURCES.get(str(software).lower().replace(" ", ""), "movement"),
        "path": ds.attrs.get("source_file"),
        "fps": float(fps) if fps else None,
    }
    return df
