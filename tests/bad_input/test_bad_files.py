"""Damaged files: empty, cut in half or random bytes, a folder, a missing path, wrong content.

Every reader and every command's input is an error naming the file; nothing it was given is
modified (the runner compares the bytes).
"""

import re
import shutil

import numpy as np
import pytest
from _inputs import BAD_FILES, EVAL, SMALL, inputs
from _runner import case, check, cli_check, params, returned, silent


def _reader(name):
    import sklift.io
    import sklift.triangulation
    import sklift.utils

    for module in (sklift.io, sklift.triangulation, sklift.utils):
        if hasattr(module, name):
            return getattr(module, name)
    raise AssertionError(name)


# (reader, the clean file it is given a damaged copy of)
READERS = [
    ("read_dlc", "det_bottom.h5"),
    ("read_dlc", "det_bottom.csv"),
    ("read_detections", "det_bottom.h5"),
    ("read_detections", "det_bottom.csv"),
    ("read_detections", "bottom.slp"),
    ("read_sleap", "bottom.slp"),
    ("read_sleap", "bottom.analysis.h5"),
    ("read_anipose_calibration", "cal.toml"),
    ("read_orthogonal_calibration", "cal.json"),
    ("load_model", "model.skops"),
    ("load_model", "model.joblib"),
]
FOLDER_READERS = [
    ("read_dlc", ".h5"),
    ("read_detections", ".slp"),
    ("read_sleap", ".slp"),
    ("read_anipose_calibration", ".toml"),
    ("read_orthogonal_calibration", ".json"),
    ("load_model", ".skops"),
]


def _read_damaged(d, name, src, kind):
    path = d.bad_file(d.root / src, kind)
    d.keep(path, path.name)
    return returned(_reader(name)(path))


def _read_folder(d, name, suffix):
    path = d.tmp("dir") / f"folder{suffix}"
    path.mkdir()
    return returned(_reader(name)(path))


def _read_missing(d, name, suffix):
    return returned(_reader(name)(d.root / f"missing{suffix}"))


def _h5_other_key(d):
    import h5py

    from sklift.io import read_dlc

    path = d.tmp("h5") / "other.h5"
    with h5py.File(path, "w") as f:
        f["weights"] = np.zeros(3)
    return returned(read_dlc(path))


def _csv_no_header(d):
    from sklift.io import read_dlc

    path = d.tmp("csv") / "plain.csv"
    np.savetxt(path, np.ones((5, 6)), delimiter=",")
    return returned(read_dlc(path))


def _csv_cut_row(d):
    from sklift.io import read_dlc

    text = (d.root / "det_bottom.csv").read_text()
    path = d.tmp("csv") / "cut.csv"
    path.write_text(text[: len(text) - 40])
    return returned(read_dlc(path))


def _sleap_inf(d):
    import h5py

    from sklift.io import read_sleap

    path = d.tmp("slp") / "inf.analysis.h5"
    shutil.copy(d.root / "bottom.analysis.h5", path)
    with h5py.File(path, "r+") as f:
        tracks = f["tracks"][...]
        tracks[0, 0, 0, 5] = np.inf
        f["tracks"][...] = tracks
    return silent(f"no error: the inf at frame 5 was read as {read_sleap(path).iloc[5, 0]}")


def _tri_detections(d, kind, src):
    bad = d.bad_file(d.root / src, kind, name=f"det_bottom{src[src.index('.') :]}")
    return cli_check(
        "triangulate", *d.pairs("det_", bottom=bad), "--calibration", d.root / "cal.json",
        "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


def _tri_calibration(d, kind, src):
    return cli_check(
        "triangulate", *d.pairs("det_"), "--calibration", d.bad_file(d.root / src, kind),
        "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


def _cylinder(d, kind, which):
    marks, pairs = d.root / "marks.csv", d.pairs("cal_")
    if which == "marks":
        marks = d.bad_file(marks, kind)
    else:
        pairs = d.pairs("cal_", bottom=d.bad_file(d.root / "cal_bottom.h5", kind))
    return cli_check(
        "calibrate", "cylinder", *pairs, "--heights", "10,40,70", "--floor-marks", marks,
        "--out", d.tmp("o") / "c.json",
    )  # fmt: skip


def _board(d, kind):
    """sklift calibrate board with folders of unreadable images (or none)."""
    folders = []
    for cam in ("cam1", "cam2"):
        folder = d.tmp(cam) / "images"
        folder.mkdir()
        if kind != "no images":
            for i in range(3):
                data = b"" if kind == "empty" else np.random.default_rng(i).bytes(2048)
                (folder / f"img{i}.png").write_bytes(data)
        folders.append(f"{cam}={folder}")
    return cli_check(
        "calibrate", "board", *folders, "--board", "9x6", "--square", "25",
        "--out", d.tmp("o") / "c.toml",
    )  # fmt: skip


# label: (the command run with a damaged copy of one file, the file's name in the message)
COMMANDS = {
    "cli calibrate cylinder {} detections": (
        lambda d, k: _cylinder(d, k, "det"),
        r"cal_bottom\.h5",
    ),
    "cli calibrate cylinder {} floor marks": (
        lambda d, k: _cylinder(d, k, "marks"),
        r"marks\.csv",
    ),
    "cli fit {} 3D file": (
        lambda d, k: cli_check(
            "fit", d.bad_file(d.root / "truth3d.h5", k), "--out", d.tmp("o") / "m.skops", *SMALL
        ),
        r"truth3d\.h5",
    ),
    "cli fit {} --calibration": (
        lambda d, k: cli_check(
            "fit",
            d.root / "truth3d.h5",
            "--calibration",
            d.bad_file(d.root / "cal.json", k),
            "--out",
            d.tmp("o") / "m.skops",
            *SMALL,
        ),  # fmt: skip
        r"cal\.json",
    ),
    "cli lift {} model .skops": (
        lambda d, k: cli_check(
            "lift", d.bad_file(d.model, k), d.root / "truth_xy.csv", "--out", d.tmp("o") / "o.h5"
        ),
        r"model\.skops",
    ),
    "cli lift --trust-pickle {} .joblib": (
        lambda d, k: cli_check(
            "lift",
            "--trust-pickle",
            d.bad_file(d.root / "model.joblib", k),
            d.root / "truth_xy.csv",
            "--out",
            d.tmp("o") / "o.h5",
        ),  # fmt: skip
        r"model\.joblib",
    ),
    "cli lift {} detections": (
        lambda d, k: cli_check(
            "lift", d.model, d.bad_file(d.root / "truth_xy.csv", k), "--out", d.tmp("o") / "o.h5"
        ),
        r"truth_xy\.csv",
    ),
    "cli evaluate {} 3D file": (
        lambda d, k: cli_check("evaluate", d.bad_file(d.root / "truth3d.csv", k), *EVAL),
        r"truth3d\.csv",
    ),
}

CASES = [
    *(
        case(
            f"{name} {kind} {src[src.index('.') :]}",
            lambda d, n=name, s=src, k=kind: _read_damaged(d, n, s, k),
            (re.escape(src),),
        )
        for kind in BAD_FILES
        for name, src in READERS
    ),
    *(
        case(
            f"{name} a folder named *{suffix}",
            lambda d, n=name, s=suffix: _read_folder(d, n, s),
            (r"folder|directory|not a file",),
        )
        for name, suffix in FOLDER_READERS
    ),
    *(
        case(
            f"{name} a missing file",
            lambda d, n=name, s=suffix: _read_missing(d, n, s),
            (r"missing" + re.escape(suffix), r"not found|no such|does not exist"),
        )
        for name, suffix in FOLDER_READERS
    ),
    case("read_dlc HDF5 without a DataFrame", _h5_other_key, (r"other\.h5",)),
    case("read_dlc CSV without header rows", _csv_no_header, (r"plain\.csv", r"header")),
    case("read_dlc CSV last row cut", _csv_cut_row, (r"cut\.csv", r"row|line|truncat")),
    case("read_sleap inf in tracks", _sleap_inf, (r"inf",)),
    *(
        case(
            f"cli triangulate {kind} detections {src[src.index('.') :]}",
            lambda d, k=kind, s=src: _tri_detections(d, k, s),
            (re.escape(f"det_bottom{src[src.index('.') :]}"),),
        )
        for kind in BAD_FILES
        for src in ("det_bottom.h5", "det_bottom.csv", "bottom.slp")
    ),
    *(
        case(
            f"cli triangulate {kind} calibration {src[src.index('.') :]}",
            lambda d, k=kind, s=src: _tri_calibration(d, k, s),
            (re.escape(src),),
        )
        for kind in BAD_FILES
        for src in ("cal.json", "cal.toml")
    ),
    *(
        case(name.format(kind), lambda d, fn=fn, k=kind: fn(d, k), (words,))
        for kind in BAD_FILES
        for name, (fn, words) in COMMANDS.items()
    ),
    *(
        case(
            f"cli calibrate board {kind} image files",
            lambda d, k=kind: _board(d, k),
            (r"img0\.png|images|image",),
        )
        for kind in ("empty", "random", "no images")
    ),
]


@pytest.mark.parametrize("c", params(CASES))
def test_files(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
