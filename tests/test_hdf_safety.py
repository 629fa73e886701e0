"""Pose and detection .h5 files are read without unpickling anything.

``pd.read_hdf`` runs the pickles of an object column, and PyTables those of any attribute
that looks like a pickle as soon as it opens a node: a DeepLabCut file from elsewhere could
run code in ``read_dlc``, ``read_detections`` and the commands that read them.  Each
malicious file here writes a marker file when unpickled; sklift must refuse it (naming the
file) and the marker must not appear, while real files read exactly as pandas reads them.
"""

import pickle
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

from sklift.cli import main
from sklift.datasets import simulate_session
from sklift.io import read_detections, read_dlc, write_anipose_calibration, write_dlc
from sklift.io._safe_hdf import read_pandas_hdf

h5py = pytest.importorskip("h5py")
pytest.importorskip("tables")  # pandas writes the files

KEY = "df_with_missing"


class Payload:
    """Unpickling it creates ``marker``: what a malicious file would do, harmlessly."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _object_block(frame, path, marker):
    """The issue's file: one cell of the block an object that runs code when unpickled."""
    evil = frame.astype(object)
    evil.iloc[0, 0] = Payload(marker)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pandas warns that it pickles the block
        evil.to_hdf(path, key=KEY, format="fixed", mode="w")


def _object_labels(frame, path, marker):
    """A row index of mixed types, which pandas stores as pickled objects."""
    evil = frame.copy()
    evil.index = [Payload(marker), *range(1, len(frame))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        evil.to_hdf(path, key=KEY, format="fixed", mode="w")


def _pickled_attribute(node, name, fmt):
    def make(frame, path, marker):
        frame.to_hdf(path, key=KEY, format=fmt, mode="w")
        with h5py.File(path, "a") as f:  # as PyTables stores a Python object: a pickle
            f[node].attrs[name] = np.bytes_(pickle.dumps(Payload(marker), protocol=0))

    return make


EVIL = {
    "object block": (_object_block, "block0_values"),
    "object labels": (_object_labels, "axis1"),
    "table column labels": (
        _pickled_attribute(f"{KEY}/table", "values_block_0_kind", "table"),
        "values_block_0_kind",
    ),
    "table info": (_pickled_attribute(KEY, "info", "table"), "'info'"),
    "index name": (_pickled_attribute(f"{KEY}/axis1", "name", "fixed"), "'name'"),
}


@pytest.fixture(scope="module")
def session():
    return simulate_session(n_frames=20, random_state=1)


@pytest.fixture(scope="module")
def good(tmp_path_factory, session):
    """Detections per camera, their calibration and the 3D poses, as sklift writes them."""
    root = tmp_path_factory.mktemp("good")
    cameras = list(dict.fromkeys(session.detections.columns.get_level_values(0)))
    write_dlc(session.detections, {c: root / f"det_{c}.h5" for c in cameras})
    write_anipose_calibration(list(session.rig), root / "calibration.toml")
    pairs = [f"{c}={root / f'det_{c}.h5'}" for c in cameras]
    args = ["triangulate", *pairs, "--calibration", str(root / "calibration.toml")]
    assert main([*args, "--out", str(root / "poses3d.h5")]) == 0
    return {"root": root, "cameras": cameras, "pairs": pairs}


@pytest.fixture(scope="module")
def model(good):
    out = good["root"] / "model.skops"
    args = ["fit", str(good["root"] / "poses3d.h5"), "--view", "xy", "--model", "linear"]
    args += ["--preset", "small", "--epochs", "1", "--threads", "1", "--out", str(out)]
    assert main(args) == 0
    return out


@pytest.fixture(params=list(EVIL))
def evil(request, tmp_path):
    """``(make, found)``: writes a malicious copy of a frame; ``found`` is in the message."""
    return EVIL[request.param]


def _evil_copy(make, source, tmp_path, name="evil.h5"):
    marker = tmp_path / "payload_ran"
    path = tmp_path / name
    make(pd.read_hdf(source, key=KEY), path, marker)
    assert not marker.exists()
    return path, marker


# ----------------------------------------------------------------------------------------------
# The readers
# ----------------------------------------------------------------------------------------------


def test_malicious_file_runs_nothing_in_the_readers(evil, good, tmp_path):
    make, found = evil
    path, marker = _evil_copy(make, good["root"] / "det_bottom.h5", tmp_path)
    for read in (read_dlc, read_detections, lambda p: read_detections({"bottom": p})):
        with pytest.raises(ValueError, match="pickled") as info:
            read(path)
        message = str(info.value)
        assert str(path) in message and KEY in message and found in message
        assert "re-save" in message
        assert not marker.exists()


def test_pandas_runs_the_payload_that_sklift_refuses(good, tmp_path):
    # What the tests above guard against: pd.read_hdf unpickles the file's objects.
    path, marker = _evil_copy(_object_block, good["root"] / "det_bottom.h5", tmp_path)
    pd.read_hdf(path, key=KEY)
    assert marker.exists()


def test_pickle_in_an_attribute_sklift_does_not_use_runs_nothing(good, tmp_path):
    # PyTables unpickles the root's attributes when it opens the file; h5py never does.
    source = good["root"] / "det_bottom.h5"
    make = _pickled_attribute("/", "note", "table")
    path, marker = _evil_copy(make, source, tmp_path)
    df = read_dlc(path)
    assert not marker.exists()
    np.testing.assert_array_equal(df.to_numpy(), read_dlc(source).to_numpy())


# ----------------------------------------------------------------------------------------------
# The commands
# ----------------------------------------------------------------------------------------------


def _refused(capsys, command, path, marker):
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith(f"sklift {command}: error: "), err
    assert str(path) in err[-1] and "pickled" in err[-1]
    assert not marker.exists()


def test_triangulate_refuses_a_malicious_detection_file(good, tmp_path, capsys):
    path, marker = _evil_copy(_object_block, good["root"] / "det_side1.h5", tmp_path)
    pairs = [p if not p.startswith("side1=") else f"side1={path}" for p in good["pairs"]]
    args = ["triangulate", *pairs, "--calibration", str(good["root"] / "calibration.toml")]
    assert main([*args, "--out", str(tmp_path / "out.h5")]) == 1
    _refused(capsys, "triangulate", path, marker)
    assert not (tmp_path / "out.h5").exists()


def test_fit_and_evaluate_refuse_a_malicious_3d_file(good, tmp_path, capsys):
    path, marker = _evil_copy(_object_block, good["root"] / "poses3d.h5", tmp_path)
    args = ["fit", str(path), "--view", "xy", "--model", "linear", "--preset", "small"]
    assert main([*args, "--out", str(tmp_path / "m.skops")]) == 1
    _refused(capsys, "fit", path, marker)
    assert main(["evaluate", str(path), "--scenarios", "xy", "--preset", "small"]) == 1
    _refused(capsys, "evaluate", path, marker)


def test_lift_refuses_a_malicious_input(good, model, tmp_path, capsys):
    path, marker = _evil_copy(_object_block, good["root"] / "det_bottom.h5", tmp_path)
    assert main(["lift", str(model), str(path), "--out", str(tmp_path / "l.h5")]) == 1
    _refused(capsys, "lift", path, marker)


# ----------------------------------------------------------------------------------------------
# Real files read as pandas reads them
# ----------------------------------------------------------------------------------------------


def test_bundled_deeplabcut_file_reads_as_pandas_reads_it(shared_data):
    path = shared_data / "dlc_topview_square_arena_deepof.h5"
    expected = pd.read_hdf(path, key=KEY)
    assert_frame_equal(read_pandas_hdf(path), expected)
    df = read_dlc(path)
    np.testing.assert_array_equal(df.to_numpy(), expected.to_numpy())
    assert list(df.columns) == [c[1:] for c in expected.columns]


@pytest.mark.parametrize("name", ["det_bottom.h5", "poses3d.h5"])
def test_sklift_written_files_read_as_pandas_reads_them(good, name):
    path = good["root"] / name
    assert_frame_equal(read_pandas_hdf(path), pd.read_hdf(path, key=KEY))


def _labels(frame):
    images = [f"labeled-data/video1/img{i:03d}.png" for i in range(len(frame))]
    return frame.set_axis(images, axis=0)


def _labels_three_levels(frame):
    index = pd.MultiIndex.from_tuples(
        [("labeled-data", "video1", f"img{i:03d}.png") for i in range(len(frame))]
    )
    return frame.set_axis(index, axis=0)


def _multi_animal(frame):
    columns = pd.MultiIndex.from_tuples(
        [(s, "mouse1", k, c) for s, k, c in frame.columns],
        names=["scorer", "individuals", "bodyparts", "coords"],
    )
    return frame.set_axis(columns, axis=1)


def _gaps(frame):
    out = frame.copy()
    out.iloc[2:5, :6] = np.nan
    return out


def _mixed_numbers(frame):
    out = frame.iloc[:, :3].astype({frame.columns[0]: "int64"})
    out[(frame.columns[0][0], "flag", "set")] = True  # a block of each: int, float, bool
    return out


LAYOUTS = {
    "frames": lambda f: f,
    "float32": lambda f: f.astype("float32"),
    "gaps": _gaps,
    "image paths": _labels,
    "labelled-data folders": _labels_three_levels,
    "multi-animal": _multi_animal,
    "mixed numbers": _mixed_numbers,
}


@pytest.mark.parametrize("fmt", ["fixed", "table"])
@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_pandas_layouts_read_as_pandas_reads_them(shared_data, tmp_path, fmt, layout):
    source = pd.read_hdf(shared_data / "dlc_topview_square_arena_deepof.h5", key=KEY).iloc[:30]
    frame = LAYOUTS[layout](source)
    path = tmp_path / "f.h5"
    try:
        frame.to_hdf(path, key=KEY, format=fmt, mode="w")
    except ValueError:  # pandas' table cannot hold a MultiIndex on both axes
        assert fmt == "table" and layout == "labelled-data folders"
        return
    assert_frame_equal(read_pandas_hdf(path), pd.read_hdf(path, key=KEY))


def test_refused_layout_names_file_key_and_what_was_found(tmp_path):
    path = tmp_path / "dates.h5"
    frame = pd.DataFrame({"x": [1.0, 2.0]}, index=pd.date_range("2024-01-01", periods=2))
    frame.to_hdf(path, key=KEY, format="fixed", mode="w")
    with pytest.raises(ValueError, match=r"dates\.h5.*df_with_missing.*datetime64"):
        read_pandas_hdf(path)
