"""Repeated train/test evaluation of a lifting model, chunk by chunk, on joblib."""

from __future__ import annotations

import numbers
import time

import numpy as np
import pandas as pd
import sklearn
from sklearn.base import clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.model_selection import check_cv
from sklearn.pipeline import Pipeline
from sklearn.utils import _safe_indexing, indexable
from sklearn.utils.metadata_routing import MetadataRequest, get_routing_for_object
from sklearn.utils.parallel import Parallel, delayed

from sklift.metrics._pose import _column_names
from sklift.metrics._scorer import (
    _POSE_SCORERS,
    _call_with_groups,
    _groups_mode,
    _has_explicit_param,
    _SequenceScorer,
    get_scorer,
)
from sklift.model_selection._split import ChunkShuffleSplit
from sklift.utils import sequence_ids

__all__ = ["EvaluationResult", "evaluate_lifter"]

DEFAULT_CHUNK_SIZE = 135


def _default_chunk_size(estimator):
    """The receptive field of the estimator if one of its parameters gives it, else 135.

    Looks (at any depth of ``get_params``) for an int ``window``, else for ``filter_widths``
    (the receptive field is the product of the widths).
    """
    params = estimator.get_params(deep=True) if hasattr(estimator, "get_params") else {}
    windows, widths = [], []
    for key, value in params.items():
        name = key.rsplit("__", 1)[-1]
        if name == "window" and isinstance(value, numbers.Integral) and value >= 1:
            windows.append(int(value))
        elif name == "filter_widths" and value is not None:
            try:
                widths.append(int(np.prod([int(w) for w in value])))
            except (TypeError, ValueError):
                continue
    if windows:
        return max(windows)
    if widths:
        return max(widths)
    return DEFAULT_CHUNK_SIZE


def _nested_estimators(estimator):
    yield estimator
    if hasattr(estimator, "get_params"):
        for value in estimator.get_params(deep=True).values():
            if hasattr(value, "get_params") and not isinstance(value, type):
                yield value


def _request_groups(estimator):
    """A clone of ``estimator`` whose inner steps request ``groups`` where they take it.

    Every nested estimator whose ``fit``, ``predict`` or ``transform`` has a ``groups``
    argument and has not been told otherwise gets ``set_<method>_request(groups=True)``,
    so that a ``Pipeline`` or ``TransformedTargetRegressor`` routes the chunk ids to it.
    Requests the user set (True, False or an alias) are kept.
    """
    estimator = clone(estimator)
    with sklearn.config_context(enable_metadata_routing=True):
        for obj in _nested_estimators(estimator):
            try:
                routing = get_routing_for_object(obj)
            except Exception:  # objects without routing support
                continue
            if not isinstance(routing, MetadataRequest):
                continue
            for method in ("fit", "predict", "transform"):
                setter = getattr(obj, f"set_{method}_request", None)
                if setter is None or not _has_explicit_param(getattr(obj, method, None), "groups"):
                    continue
                if getattr(routing, method).requests.get("groups") is None:
                    setter(groups=True)
    return estimator


def _splitter_uses_groups(cv):
    """Whether ``cv.split`` uses ``groups`` (KFold would warn that it ignores them)."""
    if not hasattr(cv, "get_metadata_routing"):
        return True
    try:
        return bool(get_routing_for_object(cv).consumes("split", ["groups"]))
    except Exception:  # splitters without routing support
        return True


def _run_ids(indices, sequence):
    """Ids of the runs of consecutive rows of one sequence among ``indices``."""
    indices = np.asarray(indices)
    if indices.size == 0:
        return np.zeros(0, dtype=int)
    new = np.ones(indices.shape[0], dtype=bool)
    new[1:] = (np.diff(indices) != 1) | (sequence[indices[1:]] != sequence[indices[:-1]])
    return np.cumsum(new) - 1


def _target_space(estimator):
    """``(regressor, transformer, X -> X for the regressor)`` of a fitted TTR, else None.

    Applies to a ``TransformedTargetRegressor`` with a transformer (or func), alone or as the
    last step of a ``Pipeline``.
    """
    head = None
    if isinstance(estimator, Pipeline):
        head, estimator = estimator[:-1], estimator[-1]
    if not isinstance(estimator, TransformedTargetRegressor):
        return None
    if estimator.transformer is None and estimator.func is None:
        return None
    transformer = getattr(estimator, "transformer_", None)
    if transformer is None or not hasattr(transformer, "inverse_transform"):
        return None
    return estimator.regressor_, transformer, head


def _to_target_space(transformer, y):
    """``y`` in the space the TTR's regressor is fitted in (as TTR.fit transforms it)."""
    values = np.asarray(y, dtype=float)
    one_d = values.ndim == 1
    z = np.asarray(transformer.transform(values.reshape(-1, 1) if one_d else values), dtype=float)
    if one_d and z.ndim == 2 and z.shape[1] == 1:
        z = z.ravel()
    columns = _column_names(y)
    if columns is not None and z.ndim == 2 and z.shape[1] == len(columns):
        return pd.DataFrame(z, columns=columns, index=getattr(y, "index", None))
    return z


def _score(scorer, estimator, X, y, groups):
    if isinstance(scorer, _SequenceScorer):
        return float(scorer(estimator, X, y, groups=groups))
    return float(scorer(estimator, X, y))


def _fit_and_score(
    estimator,
    X,
    y,
    train,
    test,
    chunk,
    sequence,
    scorer,
    fit_mode,
    return_train_score,
    return_estimator,
):
    """Fit on ``train``, score on ``test`` (and ``train``); one split of evaluate_lifter."""

    def groups_of(rows):
        return chunk[rows] if chunk is not None else _run_ids(rows, sequence)

    X_train, y_train = _safe_indexing(X, train), _safe_indexing(y, train)
    X_test, y_test = _safe_indexing(X, test), _safe_indexing(y, test)
    start = time.time()
    _call_with_groups(estimator, "fit", X_train, y_train, groups=groups_of(train), mode=fit_mode)
    fit_time = time.time() - start
    start = time.time()
    result = {"test": _score(scorer, estimator, X_test, y_test, groups_of(test))}
    result["score_time"] = time.time() - start
    result["fit_time"] = fit_time
    if return_train_score:
        result["train"] = _score(scorer, estimator, X_train, y_train, groups_of(train))
    space = _target_space(estimator)
    if hasattr(estimator, "_score_z"):  # a ViewLifter: the depth in its target scaler's units
        parts = [("test", X_test, y_test, test)]
        if return_train_score:
            parts.append(("train", X_train, y_train, train))
        for name, X_part, y_part, rows in parts:
            result[f"{name}_z"] = estimator._score_z(X_part, y_part, groups=groups_of(rows))
    elif space is not None:
        regressor, transformer, head = space
        parts = [("test", X_test, y_test, test)]
        if return_train_score:
            parts.append(("train", X_train, y_train, train))
        for name, X_part, y_part, rows in parts:
            Xt = X_part if head is None else head.transform(X_part)
            z = _to_target_space(transformer, y_part)
            result[f"{name}_z"] = _score(scorer, regressor, Xt, z, groups_of(rows))
    if return_estimator:
        result["estimator"] = estimator
    return result


def _sequence_aware(scorer):
    """scikit-learn's ``predict`` scorers as sequence-aware scorers (same metric and sign)."""
    if isinstance(scorer, _SequenceScorer):
        return scorer
    score_func = getattr(scorer, "_score_func", None)
    if score_func is not None and getattr(scorer, "_response_method", None) == "predict":
        return _SequenceScorer(score_func, scorer._sign, dict(getattr(scorer, "_kwargs", {})))
    return scorer


class EvaluationResult:
    """The result of :func:`evaluate_lifter`: one row per split, and their mean and std.

    Parameters
    ----------
    splits : DataFrame
        One row per split (see :func:`evaluate_lifter` for the columns).
    cv : object
        The splitter that made the splits.
    scoring : str or callable
        The scoring used.
    estimators : list of estimator, default=None
        The fitted estimator of each split, when asked for.
    indices : list of (ndarray, ndarray), default=None
        The ``(train, test)`` rows of each split.

    Attributes
    ----------
    splits : DataFrame
        As given.
    summary : DataFrame
        Mean and standard deviation (``ddof=1``, as pandas) over the splits of every column of
        ``splits`` but ``split``: one row per column, columns ``mean`` and ``std``.
    cv, scoring, estimators, indices : object
        As given.

    See Also
    --------
    evaluate_lifter : Makes this result.

    Examples
    --------
    >>> import pandas as pd
    >>> from sklift.model_selection import EvaluationResult
    >>> splits = pd.DataFrame({"split": [0, 1], "test_error": [1.0, 3.0]})
    >>> EvaluationResult(splits, cv=None, scoring="mpjpe").summary
                mean       std
    test_error   2.0  1.414214
    """

    def __init__(self, splits, *, cv, scoring, estimators=None, indices=None):
        self.splits = splits
        self.cv = cv
        self.scoring = scoring
        self.estimators = estimators
        self.indices = indices
        values = splits.drop(columns=["split"], errors="ignore")
        self.summary = pd.DataFrame({"mean": values.mean(), "std": values.std()})

    def __repr__(self):
        scoring = self.scoring if isinstance(self.scoring, str) else repr(self.scoring)
        cv = " ".join(repr(self.cv).split())
        width = max((len(str(name)) for name in self.summary.index), default=0)
        lines = [
            f"  {name!s:<{width}}  {row['mean']:.4g} ± {row['std']:.2g}"
            for name, row in self.summary.iterrows()
        ]
        head = f"EvaluationResult: {len(self.splits)} split(s) of {cv}, scoring={scoring!r}"
        return "\n".join([head, *lines])


def evaluate_lifter(
    estimator,
    X,
    y,
    *,
    groups=None,
    cv=None,
    scoring="mpjpe",
    n_dims=None,
    n_jobs=None,
    return_train_score=True,
    return_estimator=False,
    verbose=0,
):
    """Evaluate a lifting model on repeated shuffled chunk splits (the paper's protocol).

    For each split of ``cv``, a clone of ``estimator`` is fitted on the train rows and scored
    on the test rows (and the train rows).  With a :class:`ChunkShuffleSplit`, each chunk is
    its own sequence: its chunk ids (:meth:`ChunkShuffleSplit.chunk_ids`) are the ``groups``
    of ``fit`` and ``predict``, so no test frame sees train frames as temporal context.  With
    any other splitter, each run of consecutive rows of one sequence within the train (or
    test) rows is a sequence.  ``groups`` reach the estimator when it takes them: directly
    when its ``fit``/``predict`` has a ``groups`` argument, and through scikit-learn's
    metadata routing for a ``Pipeline`` or ``TransformedTargetRegressor`` (the inner steps
    that take ``groups`` are made to request it on a clone; requests you set are kept).
    Estimators without ``groups`` (a ``Ridge``) are fitted and scored as ``cross_validate``
    does, with the same numbers.

    The splits run on joblib: ``n_jobs`` processes, or a Dask cluster with
    ``joblib.parallel_config(backend="dask")`` and a ``distributed.Client``.

    Parameters
    ----------
    estimator : estimator
        A regressor, e.g. ``TransformedTargetRegressor(make_pipeline(StandardScaler(),
        TemporalConvLifter()), transformer=StandardScaler())``. It is cloned, never changed.
    X : array-like of shape (n_frames, n_features)
        Inputs, rows in time order.
    y : array-like of shape (n_frames, n_targets)
        Targets, e.g. depth per keypoint ``(n_frames, n_keypoints)`` or full poses
        ``(n_frames, n_keypoints * 3)``.  A DataFrame with columns such as ``nose_z`` lets the
        pose metrics infer ``n_dims``.
    groups : array-like of shape (n_frames,), default=None
        Sequence id per row (contiguous rows with one id are a sequence); None means one
        sequence.  Passed to ``cv.split``.
    cv : int, cross-validation splitter or iterable, default=None
        None: ``ChunkShuffleSplit(chunk_size, n_splits=10, test_size=0.2)`` with
        ``chunk_size`` the estimator's receptive field when one of its parameters (at any
        depth) is an int ``window`` or a ``filter_widths`` (their product), else 135.  An
        int: the number of splits of that splitter.  Pass
        ``ChunkShuffleSplit(chunk_size=1)`` for the paper's per-frame shuffle of the linear
        model, and a ``random_state`` for repeatable splits.
    scoring : str or callable, default="mpjpe"
        ``"mpjpe"``, ``"p_mpjpe"``, ``"n_mpjpe"``, a scikit-learn scorer name or a scorer
        callable ``scorer(estimator, X, y)``.  scikit-learn's ``predict`` scorers are made to
        predict sequence by sequence too.
    n_dims : int, default=None
        Coordinates per keypoint for a pose scoring given by name (1 for depth only, 3 for
        full poses); None infers it from the columns of a DataFrame ``y``.
    n_jobs : int, default=None
        Splits run in parallel (joblib; None means 1 unless in a ``parallel_config``).
    return_train_score : bool, default=True
        Also score the train rows.
    return_estimator : bool, default=False
        Keep each split's fitted estimator in the result.
    verbose : int, default=0
        Verbosity of joblib.

    Returns
    -------
    result : EvaluationResult
        ``result.splits`` is a DataFrame with one row per split and columns ``split``,
        ``train_error``, ``test_error`` (the positive error, e.g. MPJPE in the units of ``y``,
        mm for sklift's poses; for a scoring where greater is better the columns are
        ``train_score``, ``test_score``), ``fit_time``, ``score_time`` (seconds, test scoring)
        and, when the estimator is a ``TransformedTargetRegressor`` (alone or ending a
        ``Pipeline``) with a transformer, ``train_error_z``, ``test_error_z``: the error of its
        inner regressor measured in the transformer's space (z-units for a scaler), the space
        its loss is minimised in.  The main columns are in the original units of ``y`` there
        too, since ``TransformedTargetRegressor.predict`` inverts the transform.
        ``result.summary`` holds the mean and std of each column.

    Raises
    ------
    ValueError
        If a pose scoring cannot tell ``n_dims``, or the splitter cannot split the data.

    See Also
    --------
    ChunkShuffleSplit : The default splitter.
    sklift.metrics.get_scorer : The scorers by name.
    sklearn.model_selection.cross_validate : The scikit-learn counterpart (same numbers for
        estimators without ``groups``).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn.linear_model import Ridge
    >>> from sklift.model_selection import ChunkShuffleSplit, evaluate_lifter
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(200, 4))
    >>> y = X @ rng.normal(size=(4, 3)) + 0.1 * rng.normal(size=(200, 3))
    >>> cv = ChunkShuffleSplit(chunk_size=20, n_splits=3, random_state=0)
    >>> result = evaluate_lifter(Ridge(), X, y, cv=cv, n_dims=3)
    >>> list(result.splits.columns)
    ['split', 'train_error', 'test_error', 'fit_time', 'score_time']
    >>> bool(result.summary.loc["test_error", "mean"] < 0.3)
    True
    """
    X, y, groups = indexable(X, y, groups)
    sequence = sequence_ids(X, groups)

    if cv is None or (isinstance(cv, numbers.Integral) and not isinstance(cv, bool)):
        cv = ChunkShuffleSplit(
            chunk_size=_default_chunk_size(estimator),
            n_splits=10 if cv is None else int(cv),
            test_size=0.2,
        )
    else:
        cv = check_cv(cv)

    if isinstance(scoring, str):
        name = scoring[4:] if scoring.startswith("neg_") else scoring
        pose = name in _POSE_SCORERS
        scorer = get_scorer(scoring, **({"n_dims": n_dims} if n_dims is not None else {}))
        if pose and n_dims is None and _column_names(y) is None:
            raise ValueError(
                f"scoring={scoring!r} needs to know the coordinates per keypoint of y, which is "
                f"an array of shape {np.shape(y)} without feature names: pass n_dims (1 for "
                "depth only, 3 for full poses) or y as a DataFrame with columns like 'nose_z'."
            )
    elif callable(scoring):
        scorer = scoring
    else:
        raise ValueError(
            f"scoring must be a scorer name or a callable scorer(estimator, X, y), got "
            f"{scoring!r}. For several metrics, call evaluate_lifter once per metric."
        )
    scorer = _sequence_aware(scorer)
    error = getattr(scorer, "_sign", 1) < 0

    indices = list(cv.split(X, y, groups if _splitter_uses_groups(cv) else None))
    chunk = cv.chunk_ids(X, groups) if hasattr(cv, "chunk_ids") else None

    template = _request_groups(estimator)
    fit_mode = _groups_mode(template, "fit")

    parallel = Parallel(n_jobs=n_jobs, verbose=verbose)
    results = parallel(
        delayed(_fit_and_score)(
            clone(template),
            X,
            y,
            train,
            test,
            chunk,
            sequence,
            scorer,
            fit_mode,
            return_train_score,
            return_estimator,
        )
        for train, test in indices
    )

    kind = "error" if error else "score"
    sign = -1.0 if error else 1.0
    rows = []
    for i, res in enumerate(results):
        row = {"split": i}
        if return_train_score:
            row[f"train_{kind}"] = sign * res["train"]
        row[f"test_{kind}"] = sign * res["test"]
        if "test_z" in res:
            if return_train_score:
                row[f"train_{kind}_z"] = sign * res["train_z"]
            row[f"test_{kind}_z"] = sign * res["test_z"]
        row["fit_time"] = res["fit_time"]
        row["score_time"] = res["score_time"]
        rows.append(row)
    splits = pd.DataFrame(rows)
    return EvaluationResult(
        splits,
        cv=cv,
        scoring=scoring,
        estimators=[res["estimator"] for res in results] if return_estimator else None,
        indices=indices,
    )
