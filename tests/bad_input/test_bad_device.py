"""Devices: ``device="cuda"`` on a machine without CUDA, an unknown device, a CUDA model file.

Without CUDA, asking for it is an error saying CUDA is not available (with CUDA, the fit runs:
ok); an unknown device is an error naming it; a model saved with ``device='cuda'`` loads and
predicts on a CPU machine (ok).
"""

import pytest
import torch
from _inputs import SMALL, inputs
from _runner import OK, case, check, cli_check, compare, ok, params, returned, values

CUDA = torch.cuda.is_available()
NO_CUDA = (r"cuda|CUDA", r"not available|no CUDA|without|unavailable")
ON_CUDA = OK if CUDA else "clear error"


def _xy(d):
    return values(d.lift_X), values(d.lift_y)


def _lin(**kw):
    from sklift.nn import LinearLifter

    return LinearLifter(hidden_size=8, max_epochs=1, num_threads=1, **kw)


def _tcn(**kw):
    from sklift.nn import TemporalConvLifter

    return TemporalConvLifter(window=9, channels=8, max_epochs=1, num_threads=1, **kw)


def _cuda_fit(model):
    return ok("CUDA is available here: it trained") if CUDA else returned(model, "a model")


def _view_lifter_cuda(d):
    from sklift.lifting import ViewLifter

    return _cuda_fit(ViewLifter("xy", _lin(device="cuda")).fit(d.X2d, d.Y3d))


def _cli_fit(d, device):
    return cli_check(
        "fit", d.root / "truth3d.h5", *SMALL, "--device", device, "--out", d.tmp("o") / "m.skops",
        check=lambda res: ok("CUDA is available here: it trained"),
    )  # fmt: skip


def _saved_on_cuda(d):
    """A model whose lifter says device='cuda', saved on a CPU machine, then loaded."""
    from sklift.utils import load_model, save_model

    X, y = _xy(d)
    model = _lin(n_blocks=1, random_state=0).fit(X, y)
    ref = model.predict(X)
    model.set_params(device="cuda")
    loaded = load_model(save_model(model, d.tmp("cuda") / "m.skops"))
    return compare(loaded.predict(X), ref)


CASES = [
    case(
        "LinearLifter(device='cuda').fit",
        lambda d: _cuda_fit(_lin(device="cuda").fit(*_xy(d))),
        NO_CUDA,
        want=ON_CUDA,
    ),
    case(
        "TemporalConvLifter(device='cuda:3').fit",
        lambda d: _cuda_fit(_tcn(device="cuda:3").fit(*_xy(d))),
        (r"cuda",),
        # A machine with CUDA but fewer than 4 devices refuses cuda:3 too.
        want=OK if torch.cuda.device_count() > 3 else "clear error",
    ),
    case("ViewLifter(LinearLifter(device='cuda')).fit", _view_lifter_cuda, NO_CUDA, want=ON_CUDA),
    case(
        "LinearLifter(device='tpu').fit",
        lambda d: returned(_lin(device="tpu").fit(*_xy(d))),
        (r"device", r"tpu"),
    ),
    case(
        "LinearLifter(device=3).fit",
        lambda d: returned(_lin(device=3).fit(*_xy(d))),
        (r"device",),
    ),
    case("cli fit --device cuda", lambda d: _cli_fit(d, "cuda"), NO_CUDA, want=ON_CUDA),
    case("cli fit --device gpu", lambda d: _cli_fit(d, "gpu"), (r"--device|device", r"gpu")),
    case("load_model of a lifter with device='cuda'", _saved_on_cuda, want=OK),
]


@pytest.mark.parametrize("c", params(CASES))
def test_device(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
