"""Model files that run code when loaded, and files of the wrong content.

A joblib or pickle file (however it is named), a skops file holding a function, a zip with a
pickle inside, and a DeepLabCut ``.h5`` whose block is pickled objects are refused by the
loader and by ``sklift lift`` / ``sklift triangulate``, and their payload never runs (the
runner checks that its marker file does not exist).
"""

import json
import os
import pickle
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from _inputs import inputs
from _runner import case, check, cli_check, params, returned, values

WORDS = (r"pickle|joblib|not an sklift|not a|untrusted|not trusted|trust",)


class _Payload:
    """Unpickling this creates ``marker``: whether a loader ran code, harmlessly."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def _zip_with_pickle(path, evil):
    schema = {
        "__class__": "dict", "__module__": "builtins", "__loader__": "DictNode",
        "content": {}, "protocol": 1,
    }  # fmt: skip
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("schema.json", json.dumps(schema))
        z.writestr("payload.pkl", pickle.dumps(evil))


def _skops_os_system(path, evil):
    import skops.io as sio

    path.write_bytes(
        sio.dumps({"format": "sklift-model", "format_version": 1, "estimator": os.system})
    )


def _joblib(compress):
    def write(path, evil):
        import joblib

        joblib.dump(evil, path, compress=compress)

    return write


def _torch_save(path, evil):
    import torch

    torch.save(evil, path)


# kind: (file name, how the file is written)
PAYLOADS = {
    "joblib": ("evil.joblib", _joblib(0)),
    "joblib compressed": ("evil.joblib", _joblib(3)),
    "pickle protocol 0 named .skops": (
        "evil.skops",
        lambda p, e: p.write_bytes(pickle.dumps(e, 0)),
    ),
    "pickle protocol 1 named .skops": (
        "evil.skops",
        lambda p, e: p.write_bytes(pickle.dumps(e, 1)),
    ),
    "torch.save zip named .skops": ("evil.skops", _torch_save),
    "skops holding os.system": ("evil.skops", _skops_os_system),
    "zip holding a pickle": ("evil.skops", _zip_with_pickle),
}


def payload_file(d, kind):
    """A file of ``kind`` whose loading would create a marker file."""
    folder = d.tmp("evil")
    name, write = PAYLOADS[kind]
    path = folder / name
    write(path, _Payload(d.marker(folder / "PAYLOAD_RAN")))
    return path


def _load(d, kind):
    from sklift.utils import load_model

    return returned(load_model(payload_file(d, kind)), "a model")


def _cli_lift(d, kind):
    return cli_check(
        "lift", payload_file(d, kind), d.root / "truth_xy.csv", "--out", d.tmp("o") / "o.h5"
    )


def _cli_lift_scaler(d):
    """sklift lift with a .skops file of a PoseScaler (not a ViewLifter)."""
    from sklift.preprocessing import PoseScaler
    from sklift.utils import save_model

    path = save_model(PoseScaler().fit(values(d.Y3d)), d.tmp("m") / "scaler.skops")
    return cli_check("lift", path, d.root / "truth_xy.csv", "--out", d.tmp("o") / "o.h5")


def _skops_array(d):
    import skops.io as sio

    from sklift.utils import load_model

    path = d.tmp("m") / "array.skops"
    path.write_bytes(sio.dumps(np.zeros(3)))
    return returned(load_model(path))


def object_block_h5(d):
    """The bottom camera's DeepLabCut .h5 with its block stored as pickled objects."""
    folder = d.tmp("evil")
    evil = d.det["bottom"].astype(object)
    evil.iloc[0, 0] = _Payload(d.marker(folder / "PAYLOAD_RAN"))
    path = folder / "det_bottom.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pandas warns that it pickles the block
        evil.to_hdf(path, key="df_with_missing", format="fixed", mode="w")
    return path


def _read_object_block(d):
    from sklift.io import read_dlc

    return returned(read_dlc(object_block_h5(d)))


def _cli_triangulate_object_block(d):
    return cli_check(
        "triangulate", *d.pairs("det_", bottom=object_block_h5(d)),
        "--calibration", d.root / "cal.json", "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


H5_WORDS = (r"det_bottom\.h5", r"df_with_missing")
CASES = [
    *(
        case(f"{prefix} {kind}", lambda d, fn=fn, k=kind: fn(d, k), WORDS)
        for kind in PAYLOADS
        for prefix, fn in (("load_model", _load), ("cli lift", _cli_lift))
    ),
    case("cli lift a .skops PoseScaler", _cli_lift_scaler, (r"ViewLifter|PoseScaler",)),
    case("load_model a skops file of an array", _skops_array, (r"array\.skops",)),
    case("read_dlc .h5 of pickled objects", _read_object_block, H5_WORDS),
    case("cli triangulate .h5 of pickled objects", _cli_triangulate_object_block, H5_WORDS),
]


@pytest.mark.parametrize("c", params(CASES))
def test_pickle(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
