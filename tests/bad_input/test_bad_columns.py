"""Columns out of order: keypoints permuted, coords z, x, y, every column shuffled.

Named columns are matched by name, never by position: either the result matches the
unshuffled input's by name (ok) or it is an error that names the order (where the order
carries meaning, as in keypoint-major 3D poses for the egocentric aligner).
"""

import numpy as np
import pandas as pd
import pytest
from _inputs import inputs, lin
from _runner import OK, by_names, case, check, cli_check, compare, params, values

WORDS = (r"order|column|feature name",)
_RNG = np.random.default_rng(3)
KPS = ["Nose", "Ear_R", "Ear_L", "Head", "Trunk", "Tail_0"]
_PERM = _RNG.permutation(len(KPS))
_COLUMNS = [f"{k}_{c}" for k in KPS for c in "xyz"]
SHUFFLES = {
    "keypoints permuted": [f"{KPS[i]}_{c}" for i in _PERM for c in "xyz"],
    "coords z,x,y": [f"{k}_{c}" for k in KPS for c in "zxy"],
    "all columns shuffled": [str(c) for c in _RNG.permutation(_COLUMNS)],
}
_DET_ORDER_SEED = 4


def _transformers():
    from sklift.preprocessing import (
        EgocentricAligner,
        GapFiller,
        PoseScaler,
        ViewRotator,
        ViewSelector,
    )

    return {
        "EgocentricAligner": lambda: EgocentricAligner(nose="Nose", tail="Tail_0"),
        "ViewRotator": lambda: ViewRotator(angle=45.0),
        "ViewSelector": lambda: ViewSelector("xy"),
        "PoseScaler": lambda: PoseScaler(),
        "PoseScaler(per='axis')": lambda: PoseScaler(per="axis"),
        "GapFiller": lambda: GapFiller(),
    }


def _functions():
    from sklift.lifting import make_lifting_data
    from sklift.preprocessing import align_egocentric, rotate_view, scale_poses, split_view

    return {
        "align_egocentric": lambda X: align_egocentric(
            X, nose="Nose", tail="Tail_0", return_transform=False
        ),
        "rotate_view": lambda X: rotate_view(X, 45.0),
        "split_view": lambda X: split_view(X, "xy")[0],
        "scale_poses": lambda X: scale_poses(X),
        "scale_poses(per='axis')": lambda X: scale_poses(X, per="axis"),
        "make_lifting_data": lambda X: make_lifting_data(X)[1],
    }


def _transformer(d, name, cols):
    make = _transformers()[name]
    ref = make().set_output(transform="pandas").fit_transform(d.Y3d)
    out = make().set_output(transform="pandas").fit_transform(d.keep(d.Y3d[cols]))
    return by_names(out, ref)


def _function(d, name, cols):
    fn = _functions()[name]
    ref = fn(d.Y3d)
    out = fn(d.keep(d.Y3d[cols]))
    if not isinstance(out, pd.DataFrame) and np.shape(out) == d.Y3d.shape:
        # An array in the input's column order: compare with the reference's in that order.
        ref = pd.DataFrame(values(ref), columns=d.Y3d.columns)[cols]
        out = pd.DataFrame(values(out), columns=cols)
    elif not isinstance(ref, pd.DataFrame):
        ref = pd.DataFrame(values(ref))
    return by_names(out, ref)


def _view_lifter(d):
    from sklift.lifting import ViewLifter

    def make():
        model = ViewLifter("xy", lin()).fit(d.X2d, d.Y3d)
        return model, model.predict(d.X2d)

    return d.cached("view_lifter_columns", make)


def _vl_predict(d, cols):
    model, ref = _view_lifter(d)
    return compare(model.predict(d.keep(d.X2d[cols])), ref)


def _vl_fit_zxy(d):
    from sklift.lifting import ViewLifter

    ref_model, ref = _view_lifter(d)
    model = ViewLifter("xy", lin()).fit(d.X2d, d.keep(d.Y3d[SHUFFLES["coords z,x,y"]]))
    return by_names(
        pd.DataFrame(values(model.predict(d.X2d)), columns=model.get_feature_names_out()),
        pd.DataFrame(ref, columns=ref_model.get_feature_names_out()),
    )


def shuffled_det(d):
    """The session's detections with every column shuffled."""
    cols = list(d.det.columns)
    order = np.random.default_rng(_DET_ORDER_SEED).permutation(len(cols))
    return d.det[[cols[i] for i in order]].copy()


def _confidence(d):
    from sklift.preprocessing import ConfidenceFilter

    def run(det):
        return ConfidenceFilter().set_output(transform="pandas").fit_transform(det)

    return by_names(run(d.keep(shuffled_det(d))), run(d.det))


def _named(est, out):
    return pd.DataFrame(values(out), columns=est.get_feature_names_out())


def _fit_shuffled(d, make, ref_est, ref):
    est = make()
    out = est.fit_transform(d.keep(shuffled_det(d)))
    return by_names(_named(est, out), _named(ref_est, ref))


def _ortho_fit(d):
    from sklift.triangulation import OrthogonalTriangulator

    return _fit_shuffled(
        d, lambda: OrthogonalTriangulator.from_calibration(d.calib), d.ortho, d.ortho_ref
    )


def _dlt_fit(d):
    from sklift.triangulation import DLTTriangulator

    return _fit_shuffled(d, lambda: DLTTriangulator(d.cameras), d.dlt, d.dlt_ref)


def _cli_triangulate(d):
    from sklift.io import read_dlc

    folder = d.tmp("shuf")
    pairs, out = d.det_files(shuffled_det(d), folder), folder / "o.h5"
    return cli_check(
        "triangulate", *pairs, "--calibration", d.root / "cal.json", "--out", out,
        check=lambda res: by_names(read_dlc(out), d.ref_tri),
    )  # fmt: skip


def _cli_lift_yx(d):
    from sklift.io import read_dlc

    folder = d.tmp("shuf")
    cols = [(k, c) for k in d.truth_xy.columns.get_level_values(0).unique() for c in "yx"]
    path, out = d.write_dlc(d.truth_xy[cols], folder / "yx.csv"), folder / "o.h5"
    return cli_check(
        "lift", d.model, path, "--out", out, check=lambda res: by_names(read_dlc(out), d.ref_lift)
    )


# The transformers and functions that match shuffled columns by name (the others refuse).
MATCHED = {
    "keypoints permuted": "*",
    "coords z,x,y": {"PoseScaler", "PoseScaler(per='axis')", "GapFiller", "scale_poses",
                     "scale_poses(per='axis')"},
    "all columns shuffled": {"PoseScaler", "GapFiller", "scale_poses"},
}  # fmt: skip
TRANSFORMERS = (
    "EgocentricAligner", "ViewRotator", "ViewSelector", "PoseScaler", "PoseScaler(per='axis')",
    "GapFiller",
)  # fmt: skip
FUNCTIONS = (
    "align_egocentric", "rotate_view", "split_view", "scale_poses", "scale_poses(per='axis')",
    "make_lifting_data",
)  # fmt: skip


def _want(shuffle, name):
    return OK if MATCHED[shuffle] == "*" or name in MATCHED[shuffle] else "clear error"


_X2D_SHUFFLES = {
    "keypoints permuted": [f"{KPS[i]}_{c}" for i in _PERM for c in "xy"],
    "coords y,x": [f"{k}_{c}" for k in KPS for c in "yx"],
}

CASES = [
    *(
        case(
            f"{name} {shuffle}",
            lambda d, fn=fn, n=name, cols=cols: fn(d, n, cols),
            WORDS,
            want=_want(shuffle, name),
        )
        for shuffle, cols in SHUFFLES.items()
        for names, fn in ((TRANSFORMERS, _transformer), (FUNCTIONS, _function))
        for name in names
    ),
    *(
        # ViewLifter matches a DataFrame's columns to fit's by name.
        case(f"ViewLifter.predict {shuffle}", lambda d, cols=cols: _vl_predict(d, cols), want=OK)
        for shuffle, cols in _X2D_SHUFFLES.items()
    ),
    case("ViewLifter.fit Y3d coords z,x,y", _vl_fit_zxy, WORDS, want=OK),
    case("ConfidenceFilter detections shuffled", _confidence, WORDS, want=OK),
    case(
        "OrthogonalTriangulator.transform detections shuffled",
        lambda d: compare(d.ortho.transform(d.keep(shuffled_det(d))), d.ortho_ref),
        WORDS,
        want=OK,
    ),
    case(
        "DLTTriangulator.transform detections shuffled",
        lambda d: compare(d.dlt.transform(d.keep(shuffled_det(d))), d.dlt_ref),
        WORDS,
        want=OK,
    ),
    case("OrthogonalTriangulator.fit_transform detections shuffled", _ortho_fit, WORDS, want=OK),
    case("DLTTriangulator.fit_transform detections shuffled", _dlt_fit, WORDS, want=OK),
    case("cli triangulate shuffled file columns", _cli_triangulate, WORDS, want=OK),
    case("cli lift coords y,x in the file", _cli_lift_yx, WORDS, want=OK),
]


@pytest.mark.parametrize("c", params(CASES))
def test_columns(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
