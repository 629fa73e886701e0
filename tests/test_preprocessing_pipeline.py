"""scikit-learn's checks over the preprocessing estimators, and the lifting pipeline end to end."""

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose
from sklearn.base import clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.linear_model import Ridge
from sklearn.model_selection import KFold, cross_val_score
from sklearn.pipeline import make_pipeline
from sklearn.utils.estimator_checks import parametrize_with_checks

from sklift.datasets import load_mouse3d
from sklift.preprocessing import (
    ConfidenceFilter,
    EgocentricAligner,
    GapFiller,
    PoseScaler,
    ViewRotator,
    ViewSelector,
    align_egocentric,
    merge_view,
    split_view,
)
from sklift.utils import make_feature_names, to_flat
from sklift.utils._test_common import expected_failed_checks

# tests/test_common.py checks every estimator as built by default (or by its _test_instance);
# these are the settings that take another path through the code.
VARIANTS = [
    ViewSelector(view="xz45"),
    PoseScaler(per="axis", n_dims=1, with_mean=False),
    GapFiller(method="linear", max_gap=3),
]


@parametrize_with_checks(VARIANTS, expected_failed_checks=expected_failed_checks)
def test_sklearn_compatible_preprocessing_variants(estimator, check):
    check(estimator)


@pytest.fixture(scope="module")
def mouse():
    # Origin of the data: github.com/talmolab/stac-mjx (BSD-3-Clause).
    return load_mouse3d()


def _lifter_pipeline(keypoints):
    return make_pipeline(
        EgocentricAligner(nose="Nose", tail="Tail_0", keypoints=keypoints),
        ViewRotator(angle=45.0, axis="x"),
        ViewSelector(view="xz"),
        PoseScaler(),
        TransformedTargetRegressor(regressor=Ridge(alpha=1.0), transformer=PoseScaler()),
    )


def test_pipeline_feature_names_flow_with_set_output(mouse):
    df = pd.DataFrame(to_flat(mouse.poses), columns=make_feature_names(mouse.keypoints))
    pre = _lifter_pipeline(None)[:-1].set_output(transform="pandas")
    out = pre.fit_transform(df)
    assert list(out.columns) == make_feature_names(mouse.keypoints, "xz").tolist()
    assert_allclose(out.mean().to_numpy(), 0.0, atol=1e-9)
    # The same 2D view as split_view of the aligned poses.
    X2d, _ = split_view(align_egocentric(df, nose="Nose", tail="Tail_0")[0], "xz45")
    assert_allclose(out.to_numpy(), PoseScaler().fit_transform(X2d))


def test_pipeline_lifts_depth_end_to_end_and_maps_back_to_arena_mm(mouse):
    X = to_flat(mouse.poses)
    aligned, heading, offset = align_egocentric(
        mouse.poses, nose="Nose", tail="Tail_0", keypoints=mouse.keypoints
    )
    X2d, y = split_view(aligned, "xz45")  # target: the depth of the diagonal top-down view
    model = _lifter_pipeline(mouse.keypoints)

    # Refitted inside every split (contiguous folds, no shuffling of frames).
    scores = cross_val_score(clone(model), X, y, cv=KFold(4), scoring="neg_mean_absolute_error")
    baseline = np.abs(y - y.mean(axis=0)).mean()
    assert (-scores < 0.7 * baseline).all()

    train, test = np.arange(2700), np.arange(2700, 3600)
    model.fit(X[train], y[train])
    pred = model.predict(X[test])
    assert pred.shape == y[test].shape
    err_mm = np.abs(pred - y[test]).mean()
    target_scaler = model[-1].transformer_
    err_z = np.abs(target_scaler.transform(pred) - target_scaler.transform(y[test])).mean()
    assert 0 < err_mm < 0.7 * baseline and err_z > 0

    # Back to the arena: merge the view with the predicted depth, undo the rotation and the
    # egocentric alignment with the per-frame transform of the input poses.
    aligner = model[0]
    h, o = aligner.compute_transform(X[test])
    assert_allclose(h, heading[test])
    pose_aligned = merge_view(X2d[test], pred, "xz45")
    arena = aligner.inverse_transform(pose_aligned, heading=h, offset=o).reshape(-1, 34, 3)
    per_point = np.linalg.norm(arena - mouse.poses[test], axis=-1)
    # Only the depth is predicted, so the 3D error equals the depth error, in mm.
    assert_allclose(per_point, np.abs(pred - y[test]), atol=1e-9)
    # A perfect depth gives the arena poses back.
    exact = aligner.inverse_transform(merge_view(X2d[test], y[test], "xz45"), h, o)
    assert_allclose(exact, X[test], atol=1e-9)


@pytest.mark.parametrize("threshold", [-1.0, 1.5, 95])
def test_confidence_threshold_outside_zero_one_is_a_clear_error(threshold):
    from sklift.preprocessing import filter_by_confidence

    X = np.array([[10.0, 20.0, 0.99, 30.0, 40.0, 0.5]])
    with pytest.raises(ValueError, match=r"threshold"):
        filter_by_confidence(X, threshold=threshold)
    with pytest.raises(ValueError, match=r"threshold"):
        ConfidenceFilter(threshold=threshold).fit(X)


def test_align_egocentric_with_one_keypoint_as_nose_and_tail_is_an_error():
    from sklift.preprocessing import align_egocentric

    with pytest.raises(ValueError, match="same keypoint"):
        align_egocentric(np.zeros((2, 3, 3)), nose=0, tail=0)
