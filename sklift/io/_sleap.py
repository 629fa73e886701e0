"""SLEAP analysis files (``.analysis.h5``): read one file or one file per camera."""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from sklift.io._dlc import _check_views_agree

__all__ = ["read_sleap"]

_COORDS = ("x", "y", "likelihood")


def _import_h5py():
    try:
        import h5py
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "Reading SLEAP analysis files needs the 'h5py' package: pip install h5py."
        ) from exc
    return h5py


def _decode(value):
    """A bytes or str scalar as str."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, (bytes, np.bytes_)):
        return value.decode("utf-8", errors="replace")
    return str(value)


def _names(f, key, n, default, path):
    """Decoded names from dataset ``key``; ``default`` names when absent or empty."""
    raw = np.asarray(f[key][()]).ravel() if key in f else np.zeros(0)
    if raw.size == 0:
        return [default.format(i) for i in range(n)]
    names = [_decode(v) for v in raw.tolist()]
    if len(names) != n:
        raise ValueError(
            f"{str(path)!r}: '{key}' holds {len(names)} names but 'tracks' has {n} "
            f"{'nodes' if key == 'node_names' else 'tracks'}."
        )
    duplicated = sorted({x for x in names if names.count(x) > 1})
    if duplicated:
        raise ValueError(f"{str(path)!r}: '{key}' has duplicate names {duplicated}.")
    return names


def _read_analysis(path):
    """Positions (n_frames, n_tracks, n_nodes, 3) with likelihood, names and file metadata."""
    h5py = _import_h5py()
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"SLEAP analysis file not found: {str(path)!r}.")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(
            f"{str(path)!r} is not a SLEAP analysis file: it is not an HDF5 file ({exc})."
        ) from exc
    with f:
        keys = sorted(f.keys())
        if "tracks" not in f or not isinstance(f["tracks"], h5py.Dataset):
            hint = ""
            if "df_with_missing" in f:
                hint = " It looks like a DeepLabCut file: use sklift.io.read_dlc."
            elif "pred_points" in f or "metadata" in f:
                hint = (
                    " It looks like a SLEAP labels (.slp) file: export an analysis file with "
                    "'sleap-convert --format analysis' or File > Export Analysis HDF5."
                )
            raise ValueError(
                f"{str(path)!r} is not a SLEAP analysis file: expected a 'tracks' dataset of "
                f"shape (n_tracks, 2, n_nodes, n_frames), found {keys}.{hint}"
            )
        tracks = np.asarray(f["tracks"][()])
        if tracks.ndim != 4 or tracks.shape[1] != 2 or tracks.dtype.kind not in "biuf":
            raise ValueError(
                f"{str(path)!r} is not a SLEAP analysis file: expected numeric 'tracks' of shape "
                "(n_tracks, 2, n_nodes, n_frames) as SLEAP writes it (MATLAB, column-major "
                f"order), got {tracks.dtype} of shape {tracks.shape}."
            )
        n_tracks, _, n_nodes, n_frames = tracks.shape
        nodes = _names(f, "node_names", n_nodes, "node_{}", path)
        track_names = _names(f, "track_names", n_tracks, "track_{}", path)
        scores = None
        if "point_scores" in f:
            scores = np.asarray(f["point_scores"][()], dtype=float)
            if scores.shape != (n_tracks, n_nodes, n_frames):
                raise ValueError(
                    f"{str(path)!r}: expected 'point_scores' of shape (n_tracks, n_nodes, "
                    f"n_frames) = {(n_tracks, n_nodes, n_frames)}, got {scores.shape}."
                )
        meta = {k: (_decode(f[k][()]) if k in f else None) for k in ("video_path", "labels_path")}

    # (n_tracks, 2, n_nodes, n_frames) -> (n_frames, n_tracks, n_nodes, 2)
    xy = tracks.transpose(3, 0, 2, 1).astype(float)
    missing = ~np.isfinite(xy).all(axis=-1)
    values = np.empty((n_frames, n_tracks, n_nodes, 3))
    values[..., :2] = xy
    values[..., :2][missing] = np.nan
    if scores is None:
        lik = np.ones((n_frames, n_tracks, n_nodes))
    else:
        lik = scores.transpose(2, 0, 1)
        # SLEAP stores no score for user-labelled (proofread) points: they are certain.
        lik = np.where(np.isnan(lik), 1.0, lik)
    values[..., 2] = np.where(missing, np.nan, lik)
    return values, track_names, nodes, meta


def _select_track(track, track_names, path):
    if isinstance(track, numbers.Integral) and not isinstance(track, bool):
        if not -len(track_names) <= track < len(track_names):
            raise ValueError(
                f"Track index {track} is out of range for {str(path)!r}, which has "
                f"{len(track_names)} track(s) {track_names}."
            )
        return int(track) % len(track_names)
    if str(track) not in track_names:
        raise ValueError(f"Track {track!r} is not in {str(path)!r}, which has {track_names}.")
    return track_names.index(str(track))


def _read_one(path, track):
    values, track_names, nodes, meta = _read_analysis(path)
    n_frames = values.shape[0]
    attrs = {"scorer": "SLEAP", "source": str(path), **meta}
    if track is None and len(track_names) == 1:
        track = 0
    if track is not None:
        i = _select_track(track, track_names, path)
        columns = pd.MultiIndex.from_product([nodes, _COORDS], names=["keypoint", "coord"])
        df = pd.DataFrame(values[:, i].reshape(n_frames, -1), columns=columns)
        attrs["track"] = track_names[i]
    else:
        columns = pd.MultiIndex.from_product(
            [track_names, nodes, _COORDS], names=["individual", "keypoint", "coord"]
        )
        df = pd.DataFrame(values.reshape(n_frames, -1), columns=columns)
    df.attrs = attrs
    return df


def read_sleap(path, *, track=None):
    """Read SLEAP analysis files: one file, or one file per camera.

    Parameters
    ----------
    path : str, path-like or dict of {camera: path}
        A SLEAP analysis HDF5 file (``sleap-convert --format analysis``, or File > Export
        Analysis HDF5 in the SLEAP GUI; needs ``h5py``); or a mapping from camera name to
        such a file, giving the multi-view detections of sklift.
    track : str or int, default=None
        The track (animal) to keep, by name or index.  Needed for a dict of files when a file
        holds several tracks.

    Returns
    -------
    detections : DataFrame
        The layout of :func:`read_dlc`.  One file: columns MultiIndex ``(keypoint, coord)``
        (``(individual, keypoint, coord)`` for a file with several tracks and no ``track``),
        coords ``x, y, likelihood`` with the likelihood SLEAP's point score.  A dict: columns
        MultiIndex ``(camera, keypoint, coord)``, cameras in the dict's order.  Rows are
        frames, missing points NaN.  ``attrs`` holds the scorer (``"SLEAP"``), the source
        file, SLEAP's ``video_path`` and ``labels_path`` (None where the file has none) and
        the track kept.

    Raises
    ------
    FileNotFoundError
        If a file does not exist.
    ValueError
        If a file is not a SLEAP analysis file, the track is unknown, or cameras differ in
        frame count or keypoints.

    See Also
    --------
    read_dlc : The same for DeepLabCut files.
    to_movement : Hand the detections to the movement package.

    Notes
    -----
    SLEAP writes its analysis datasets transposed for MATLAB: ``tracks`` is
    ``(n_tracks, 2, n_nodes, n_frames)`` and ``point_scores`` ``(n_tracks, n_nodes,
    n_frames)``.  A point with a position but no score (NaN) is a user-labelled point and
    gets likelihood 1; a file without ``point_scores`` gives likelihood 1 to every point it
    has.  Tracks without names (an untracked, single-animal project) are called
    ``track_0``, ...; nodes without names ``node_0``, ...

    Examples
    --------
    >>> import os, tempfile
    >>> import h5py, numpy as np
    >>> from sklift.io import read_sleap
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = os.path.join(tmp, "bottom.analysis.h5")
    ...     with h5py.File(path, "w") as f:
    ...         _ = f.create_dataset("tracks", data=np.ones((1, 2, 2, 5)))  # tracks, xy, nodes, frames
    ...         _ = f.create_dataset("point_scores", data=np.full((1, 2, 5), 0.9))
    ...         _ = f.create_dataset("node_names", data=[b"nose", b"tailbase"])
    ...         _ = f.create_dataset("track_names", data=[b"mouse"])
    ...     df = read_sleap(path)
    >>> df.columns.names
    FrozenList(['keypoint', 'coord'])
    >>> df.shape
    (5, 6)
    >>> float(df["nose", "likelihood"].iloc[0])
    0.9
    """
    if isinstance(path, Mapping):
        if not path:
            raise ValueError("Expected at least one camera in the dict of SLEAP files.")
        frames = {}
        for camera, p in path.items():
            df = _read_one(p, track)
            if df.columns.nlevels != 2:
                raise ValueError(
                    f"Camera {camera!r}: {str(p)!r} holds several tracks "
                    f"{list(dict.fromkeys(df.columns.get_level_values(0)))}; pass track=."
                )
            frames[str(camera)] = df
        _check_views_agree(frames)
        out = pd.concat(frames, axis=1, names=["camera"])
        out.columns = out.columns.set_names(["camera", "keypoint", "coord"])
        out.attrs = {
            key: {c: f.attrs[key] for c, f in frames.items()}
            for key in ("scorer", "source", "video_path", "labels_path", "track")
        }
        return out
    return _read_one(path, track)
