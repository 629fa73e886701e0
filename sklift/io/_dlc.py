"""DeepLabCut files: read one file or one file per camera, write files DeepLabCut reads."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["read_dlc", "write_dlc"]

_DLC_KEY = "df_with_missing"


def _read_raw(path):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"DeepLabCut file not found: {str(path)!r}.")
    suffix = path.suffix.lower()
    if suffix in (".h5", ".hdf5", ".hdf"):
        try:
            df = pd.read_hdf(path)
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "Reading DeepLabCut .h5 files needs the 'tables' package: pip install tables."
            ) from exc
        except (ValueError, KeyError, OSError) as exc:
            raise ValueError(f"{str(path)!r} is not a DeepLabCut .h5 file: {exc}") from exc
    elif suffix == ".csv":
        with path.open() as f:
            first = [f.readline().split(",", 1)[0].strip() for _ in range(4)]
        n_header = 4 if first[:4] == ["scorer", "individuals", "bodyparts", "coords"] else 3
        if first[:1] != ["scorer"] or (n_header == 3 and first[1:3] != ["bodyparts", "coords"]):
            raise ValueError(
                f"{str(path)!r} is not a DeepLabCut .csv file: expected header rows "
                f"'scorer', 'bodyparts', 'coords' (and 'individuals' for multi-animal), got {first}."
            )
        df = pd.read_csv(path, header=list(range(n_header)), index_col=0)
    else:
        raise ValueError(
            f"Unsupported DeepLabCut file {str(path)!r}: expected a .h5 or .csv file, got "
            f"{suffix or 'no extension'!r}."
        )
    if not isinstance(df, pd.DataFrame) or not isinstance(df.columns, pd.MultiIndex):
        raise ValueError(
            f"{str(path)!r} is not a DeepLabCut file: its columns are not a MultiIndex."
        )
    return df


def _normalise(df, path, individual):
    names = [str(n) if n is not None else "" for n in df.columns.names]
    nlev = df.columns.nlevels
    if nlev == 3:
        levels = ["scorer", "keypoint", "coord"]
    elif nlev == 4:
        levels = ["scorer", "individual", "keypoint", "coord"]
    else:
        raise ValueError(
            f"{str(path)!r} is not a DeepLabCut file: expected 3 column levels (scorer, bodyparts, "
            f"coords) or 4 (scorer, individuals, bodyparts, coords), got {nlev}: {names}."
        )
    df = df.copy()
    df.columns = df.columns.set_names(levels)
    scorer = list(dict.fromkeys(df.columns.get_level_values("scorer")))
    df = df.droplevel("scorer", axis=1)
    if nlev == 4:
        individuals = list(dict.fromkeys(df.columns.get_level_values("individual")))
        if individual is None and len(individuals) == 1:
            individual = individuals[0]
        if individual is not None:
            if individual not in individuals:
                raise ValueError(
                    f"Individual {individual!r} is not in {str(path)!r}, which has {individuals}."
                )
            df = df.xs(individual, axis=1, level="individual")
    elif individual is not None:
        raise ValueError(
            f"{str(path)!r} is a single-animal file; individual={individual!r} cannot be selected."
        )
    df = df.apply(pd.to_numeric, errors="coerce").astype(float)
    df.index = pd.RangeIndex(len(df)) if not _is_frame_index(df.index) else df.index
    df.attrs = {"scorer": scorer[0] if len(scorer) == 1 else scorer, "source": str(path)}
    return df


def _is_frame_index(index):
    return pd.api.types.is_integer_dtype(index)


def read_dlc(path, *, individual=None):
    """Read DeepLabCut output: one file, or one file per camera.

    Parameters
    ----------
    path : str, path-like or dict of {camera: path}
        A DeepLabCut ``.h5`` (needs ``tables``) or ``.csv`` file, single- or multi-animal; or a
        mapping from camera name to such a file, giving the multi-view detections of sklift.
    individual : str, default=None
        For multi-animal files: the individual to keep.  Needed when a file holds several.

    Returns
    -------
    detections : DataFrame
        One file: columns MultiIndex ``(keypoint, coord)`` (``(individual, keypoint, coord)`` for
        a multi-animal file with several individuals and no ``individual``), coords as in the
        file (``x, y, likelihood``).  A dict: columns MultiIndex ``(camera, keypoint, coord)``,
        cameras in the dict's order.  Rows are frames.  ``attrs`` holds the scorer and source.

    Raises
    ------
    FileNotFoundError
        If a file does not exist.
    ValueError
        If a file is not DeepLabCut output, or cameras differ in frame count or keypoints.

    See Also
    --------
    write_dlc : Write files that DeepLabCut and movement read.
    sklift.utils.check_multiview : Turn the multi-view DataFrame into an array.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from sklift.io import read_dlc, write_dlc
    >>> from sklift.utils import multiview_to_frame
    >>> df = multiview_to_frame(np.ones((4, 1, 2, 3)), ["bottom"], ["nose", "tailbase"])["bottom"]
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     _ = write_dlc(df, os.path.join(tmp, "bottom.csv"))
    ...     views = read_dlc({"bottom": os.path.join(tmp, "bottom.csv")})
    >>> views.columns.names
    FrozenList(['camera', 'keypoint', 'coord'])
    >>> views.shape
    (4, 6)
    """
    if isinstance(path, Mapping):
        if not path:
            raise ValueError("Expected at least one camera in the dict of DeepLabCut files.")
        frames = {}
        for camera, p in path.items():
            df = _normalise(_read_raw(p), p, individual)
            if df.columns.nlevels != 2:
                raise ValueError(
                    f"Camera {camera!r}: {str(p)!r} holds several individuals "
                    f"{list(dict.fromkeys(df.columns.get_level_values(0)))}; pass individual=."
                )
            frames[str(camera)] = df
        _check_views_agree(frames)
        out = pd.concat(frames, axis=1, names=["camera"])
        out.columns = out.columns.set_names(["camera", "keypoint", "coord"])
        out.attrs = {
            "scorer": {c: f.attrs["scorer"] for c, f in frames.items()},
            "source": {c: f.attrs["source"] for c, f in frames.items()},
        }
        return out
    return _normalise(_read_raw(path), path, individual)


def _check_views_agree(frames):
    counts = {c: len(f) for c, f in frames.items()}
    if len(set(counts.values())) > 1:
        raise ValueError(
            f"Cameras differ in frame count: {counts}. Trim the videos to the same frames first."
        )
    kps = {
        c: list(dict.fromkeys(f.columns.get_level_values("keypoint"))) for c, f in frames.items()
    }
    ref_cam, ref = next(iter(kps.items()))
    for c, k in kps.items():
        if set(k) != set(ref):
            raise ValueError(
                f"Cameras differ in keypoints: {ref_cam!r} has {ref}, {c!r} has {k} "
                f"(missing in {c!r}: {sorted(set(ref) - set(k))}, extra: {sorted(set(k) - set(ref))})."
            )
    idx = [f.index for f in frames.values()]
    if any(not i.equals(idx[0]) for i in idx[1:]):
        raise ValueError("Cameras have the same frame count but different frame indices.")


def write_dlc(detections, path, *, scorer="sklift", force=True):
    """Write poses or detections as DeepLabCut files (``.h5`` or ``.csv``).

    Parameters
    ----------
    detections : DataFrame
        Columns MultiIndex ``(keypoint, coord)`` or ``(individual, keypoint, coord)``, as
        :func:`read_dlc` returns, or the multi-view ``(camera, keypoint, coord)`` layout.  Coords
        may be ``x, y, likelihood`` (2D) or ``x, y, z`` and more (3D).
    path : str, path-like or dict of {camera: path}
        The file; ``.h5`` (key ``df_with_missing``, as DeepLabCut writes) or ``.csv``.  For
        multi-view input: a dict from camera to path, or a string with ``{camera}`` in it.
    scorer : str, default="sklift"
        The scorer level DeepLabCut files carry.
    force : bool, default=True
        Overwrite existing files; if False, raise ``FileExistsError`` before writing anything.

    Returns
    -------
    paths : list of str
        The files written.

    See Also
    --------
    read_dlc : Read them back.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> import pandas as pd
    >>> from sklift.io import read_dlc, write_dlc
    >>> cols = pd.MultiIndex.from_product([["nose"], ["x", "y", "likelihood"]])
    >>> df = pd.DataFrame(np.ones((3, 3)), columns=cols)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     _ = write_dlc(df, os.path.join(tmp, "cam.h5"))
    ...     back = read_dlc(os.path.join(tmp, "cam.h5"))
    >>> np.array_equal(back.to_numpy(), df.to_numpy())
    True
    """
    if not isinstance(detections, pd.DataFrame) or not isinstance(
        detections.columns, pd.MultiIndex
    ):
        raise ValueError(
            "Expected a DataFrame with MultiIndex columns (keypoint, coord), (individual, keypoint, "
            f"coord) or (camera, keypoint, coord); got {type(detections).__name__}."
        )
    names = list(detections.columns.names)
    if names and names[0] == "camera":
        cameras = list(dict.fromkeys(detections.columns.get_level_values(0)))
        if isinstance(path, Mapping):
            missing = [c for c in cameras if c not in path]
            if missing:
                raise ValueError(f"No output path for camera(s) {missing}.")
            paths = {c: path[c] for c in cameras}
        elif "{camera}" in str(path):
            paths = {c: str(path).format(camera=c) for c in cameras}
        else:
            raise ValueError(
                "Multi-view detections need one file per camera: pass a dict {camera: path} or a "
                "path containing '{camera}'."
            )
        jobs = [(detections[c], p) for c, p in paths.items()]
    else:
        jobs = [(detections, path)]
    prepared = [(_with_scorer(df, scorer), Path(p)) for df, p in jobs]
    for _, p in prepared:
        if p.suffix.lower() not in (".h5", ".hdf5", ".csv"):
            raise ValueError(f"Unsupported output {str(p)!r}: expected .h5 or .csv.")
        if not force and p.exists():
            raise FileExistsError(f"{str(p)!r} exists; pass force=True to overwrite it.")
    written = []
    for df, p in prepared:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".part")
        if p.suffix.lower() == ".csv":
            df.to_csv(tmp)
        else:
            df.to_hdf(tmp, key=_DLC_KEY, format="table", mode="w")
        os.replace(tmp, p)
        written.append(str(p))
    return written


def _with_scorer(df, scorer):
    nlev = df.columns.nlevels
    if nlev == 2:
        levels = ["scorer", "bodyparts", "coords"]
    elif nlev == 3:
        levels = ["scorer", "individuals", "bodyparts", "coords"]
    else:
        raise ValueError(
            f"Expected 2 or 3 column levels ((individual,) keypoint, coord), got {nlev}."
        )
    out = pd.DataFrame(
        np.asarray(df.to_numpy(), dtype=float),
        index=pd.RangeIndex(len(df)) if not _is_frame_index(df.index) else df.index,
        columns=pd.MultiIndex.from_tuples(
            [(scorer, *map(str, c)) for c in df.columns], names=levels
        ),
    )
    return out
