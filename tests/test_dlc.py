import pandas as pd
import pytest
from numpy.testing import assert_array_equal

from sklift.io import read_dlc, write_dlc
from sklift.utils import check_multiview


@pytest.fixture(scope="module")
def real_dlc(shared_data):
    return shared_data / "dlc_topview_square_arena_deepof.h5"


def test_read_real_dlc_file(real_dlc):
    df = read_dlc(real_dlc)
    assert df.shape == (451, 42)
    assert df.columns.names == ["keypoint", "coord"]
    assert df.columns[0] == ("Nose", "x")
    assert df.attrs["scorer"].startswith("DLC_resnet50")
    assert df.xs("likelihood", axis=1, level="coord").to_numpy().max() <= 1.0


@pytest.mark.parametrize("suffix", [".h5", ".csv"])
def test_dlc_round_trip(real_dlc, tmp_path, suffix):
    df = read_dlc(real_dlc)
    (path,) = write_dlc(df, tmp_path / f"out{suffix}")
    back = read_dlc(path)
    assert back.columns.equals(df.columns)
    assert_array_equal(back.to_numpy(), df.to_numpy())


def test_written_files_have_deeplabcut_layout(real_dlc, tmp_path):
    df = read_dlc(real_dlc)
    write_dlc(df, tmp_path / "a.h5", scorer="me")
    raw = pd.read_hdf(tmp_path / "a.h5", key="df_with_missing")
    assert raw.columns.names == ["scorer", "bodyparts", "coords"]
    assert raw.columns[0] == ("me", "Nose", "x")
    write_dlc(df, tmp_path / "a.csv")
    head = (tmp_path / "a.csv").read_text().splitlines()[:3]
    assert [h.split(",")[0] for h in head] == ["scorer", "bodyparts", "coords"]


def test_multi_animal_file(tmp_path, rng):
    cols = pd.MultiIndex.from_product(
        [["sc"], ["mouse1", "mouse2"], ["nose", "tail"], ["x", "y", "likelihood"]],
        names=["scorer", "individuals", "bodyparts", "coords"],
    )
    raw = pd.DataFrame(rng.uniform(size=(5, 12)), columns=cols)
    raw.to_csv(tmp_path / "ma.csv")
    both = read_dlc(tmp_path / "ma.csv")
    assert both.columns.names == ["individual", "keypoint", "coord"]
    one = read_dlc(tmp_path / "ma.csv", individual="mouse2")
    assert_array_equal(one.to_numpy(), raw["sc"]["mouse2"].to_numpy())
    with pytest.raises(ValueError, match="Individual 'mouse3' is not in"):
        read_dlc(tmp_path / "ma.csv", individual="mouse3")
    with pytest.raises(ValueError, match="several individuals.*individual="):
        read_dlc({"bottom": tmp_path / "ma.csv"})


def test_multiview_from_files(real_dlc, tmp_path):
    df = read_dlc(real_dlc)
    write_dlc(df, tmp_path / "side.csv")
    views = read_dlc({"bottom": real_dlc, "side1": tmp_path / "side.csv"})
    assert views.columns.names == ["camera", "keypoint", "coord"]
    values, cams, kps = check_multiview(views)
    assert values.shape == (451, 2, 14, 3) and cams == ["bottom", "side1"]
    # and back to one file per camera
    paths = write_dlc(views, str(tmp_path / "{camera}.h5"))
    assert sorted(p.rsplit("/", 1)[1] for p in paths) == ["bottom.h5", "side1.h5"]


def test_multiview_mismatches_are_clear(real_dlc, tmp_path):
    df = read_dlc(real_dlc)
    write_dlc(df.iloc[:400], tmp_path / "short.csv")
    with pytest.raises(ValueError, match="differ in frame count.*'side1': 400"):
        read_dlc({"bottom": real_dlc, "side1": tmp_path / "short.csv"})
    write_dlc(df.drop(columns="Nose", level="keypoint"), tmp_path / "nonose.csv")
    with pytest.raises(ValueError, match=r"differ in keypoints.*missing in 'side1': \['Nose'\]"):
        read_dlc({"bottom": real_dlc, "side1": tmp_path / "nonose.csv"})


def test_read_dlc_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        read_dlc(tmp_path / "nope.h5")
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(ValueError, match="expected a .h5 or .csv file"):
        read_dlc(tmp_path / "x.txt")
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a DeepLabCut .csv file"):
        read_dlc(tmp_path / "x.csv")


def test_write_dlc_refuses_existing_without_force(tmp_path, rng):
    df = pd.DataFrame(
        rng.uniform(size=(2, 3)),
        columns=pd.MultiIndex.from_product([["nose"], ["x", "y", "likelihood"]]),
    )
    write_dlc(df, tmp_path / "a.csv")
    with pytest.raises(FileExistsError):
        write_dlc(df, tmp_path / "a.csv", force=False)
