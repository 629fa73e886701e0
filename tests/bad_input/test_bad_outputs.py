"""Outputs: an ``--out`` that is an input (or links to one), in a missing folder, an existing
file; the writers' refusals; the output's permissions.

An ``--out`` that is one of the command's inputs is refused even with ``--force`` (a hard
link is a new name: it is replaced and the input's bytes stay intact, ok); a missing folder
is created (ok); a failed run keeps the old output; outputs follow the umask (ok).
"""

import os
import shutil
from pathlib import Path

import pytest
from _inputs import CAMERAS, EVAL, SMALL, inputs
from _runner import OK, CliFailed, case, check, cli, cli_check, ok, params, silent

REFUSED = (r"input",)
MISSING = (r"folder|directory|does not exist|not found",)


def copies(d, names):
    """Copies of the root's files ``names`` in a fresh folder, each kept (not to be modified)."""
    folder = d.tmp("io")
    for n in names:
        shutil.copy(d.root / n, folder / n)
        d.keep(folder / n, n)
    return folder


def _tri_out_is_input(d, link):
    folder = copies(d, [f"det_{c}.h5" for c in CAMERAS])
    out = target = folder / "det_bottom.h5"
    if link == "symlink":
        out = folder / "link.h5"
        os.symlink(target, out)
    elif link == "hard link":
        out = folder / "hard.h5"
        os.link(target, out)
    return cli_check(
        "triangulate", *d.pairs("det_", folder=folder), "--calibration", d.root / "cal.json",
        "--force", "--out", out,
        # The rename replaced the name --out; the runner checks the input's bytes are intact.
        check=lambda res: ok(f"{out.name} was replaced by the output"),
    )  # fmt: skip


def _lift_out_is_input(d):
    path = copies(d, ["truth_xy.csv"]) / "truth_xy.csv"
    return cli_check("lift", d.model, path, "--force", "--out", path)


def _lift_out_links_to_model(d):
    folder = d.tmp("io")
    model = folder / "model.skops"
    shutil.copy(d.model, model)
    d.keep(model, "model.skops")
    os.symlink(model, folder / "o.h5")
    return cli_check("lift", model, d.root / "truth_xy.csv", "--force", "--out", folder / "o.h5")


def _fit_out_links_to_input(d):
    folder = copies(d, ["truth3d.h5"])
    os.symlink(folder / "truth3d.h5", folder / "m.skops")
    return cli_check("fit", folder / "truth3d.h5", "--force", "--out", folder / "m.skops", *SMALL)


def _cylinder_out_is_marks(d):
    marks = d.tmp("io") / "marks.json"
    shutil.copy(d.root / "marks.csv", marks)
    d.keep(marks, "marks.json")
    return cli_check(
        "calibrate", "cylinder", *d.pairs("cal_"), "--heights", "10,40,70",
        "--floor-marks", marks, "--force", "--out", marks,
    )  # fmt: skip


def _evaluate_out_is_input(d):
    path = copies(d, ["truth3d.csv"]) / "truth3d.csv"
    return cli_check(
        "evaluate", path, *EVAL, "--models", "linear", "--scenarios", "xy",
        "--force", "--out", path,
    )  # fmt: skip


def _lift_two_inputs_one_out(d):
    """sklift lift model a.csv b.csv --out one.h5 (no {stem}: both would write one file)."""
    folder = d.tmp("two")
    a = d.write_dlc(d.truth_xy.iloc[:100], folder / "a.csv")
    b = d.write_dlc(d.truth_xy.iloc[100:], folder / "b.csv")
    return cli_check("lift", d.model, a, b, "--out", folder / "one.h5")


def _kept_on_failure(d):
    """--force over an existing output, with a damaged input: the old output stays."""
    out = d.tmp("keep") / "o.h5"
    shutil.copy(d.root / "ref_tri.h5", out)
    d.keep(out, "the existing output")
    bad = d.bad_file(d.root / "det_bottom.h5", "truncated")
    return cli_check(
        "triangulate", *d.pairs("det_", bottom=bad), "--calibration", d.root / "cal.json",
        "--force", "--out", out,
    )  # fmt: skip


# command: (the output's name, its arguments given the output, which end with --out OUT)
COMMANDS = {
    "triangulate": (
        "o.h5",
        lambda d, out: ["triangulate", *d.pairs("det_"), "--calibration", d.root / "cal.json", "--out", out],
    ),
    "fit": ("m.skops", lambda d, out: ["fit", d.root / "truth3d.h5", *SMALL, "--out", out]),
    "lift": ("l.h5", lambda d, out: ["lift", d.model, d.root / "truth_xy.csv", "--out", out]),
    "calibrate": (
        "c.json",
        lambda d, out: [
            "calibrate", "cylinder", *d.pairs("cal_"), "--heights", "10,40,70",
            "--floor-marks", d.root / "marks.csv", "--out", out,
        ],
    ),
    "evaluate": (
        "t.md",
        lambda d, out: [
            "evaluate", d.root / "truth3d.h5", *EVAL, "--models", "linear", "--scenarios", "xy",
            "--out", out,
        ],
    ),
}  # fmt: skip


def _missing_folder(d, command):
    name, args = COMMANDS[command]
    out = d.tmp("missing") / "sub" / "sub" / name
    return cli_check(
        *args(d, out),
        check=lambda res: ok("created") if out.exists() else silent(f"exit 0, no {out}"),
    )


def _demo_out_is_file(d):
    path = d.tmp("demo") / "not_a_folder.txt"
    path.write_text("keep me")
    d.keep(path, "not_a_folder.txt")
    return cli_check("demo", "--quick", "--no-figures", "--out", path)


def _writer(name):
    from sklift.io import write_anipose_calibration, write_dlc
    from sklift.triangulation import write_orthogonal_calibration
    from sklift.utils import load_model, save_model

    return {
        "write_dlc": lambda d, m: write_dlc(d.truth, m / "p.h5"),
        "write_dlc .csv": lambda d, m: write_dlc(d.truth, m / "p.csv"),
        "save_model": lambda d, m: save_model(load_model(d.model), m / "m.skops"),
        "write_orthogonal_calibration": lambda d, m: write_orthogonal_calibration(d.ortho, m / "c.json"),
        "write_anipose_calibration": lambda d, m: write_anipose_calibration(d.cameras, m / "c.toml"),
    }[name]  # fmt: skip


def _writer_missing_folder(d, name):
    missing = d.tmp("w") / "no_such_folder"
    _writer(name)(d, missing)
    written = list(missing.rglob("*")) if missing.exists() else []
    return ok(f"wrote {written[-1].name}") if written else silent("returned, but wrote nothing")


def _write_dlc_exists(d):
    from sklift.io import write_dlc

    path = d.tmp("w") / "p.h5"
    shutil.copy(d.root / "truth3d.h5", path)
    write_dlc(d.truth_xy, d.keep(path, "p.h5"), force=False)
    return silent("replaced an existing file with force=False")


def _write_dlc_txt(d):
    from sklift.io import write_dlc

    write_dlc(d.truth, d.tmp("w") / "p.txt")
    return silent("wrote a .txt")


def _write_dlc_text_cell(d):
    from sklift.io import write_dlc

    path = d.tmp("w") / "p.h5"
    shutil.copy(d.root / "truth3d.h5", path)
    d.keep(path, "p.h5 (must stay whole)")
    bad = d.truth.copy()
    bad[bad.columns[0]] = bad[bad.columns[0]].astype(object)
    bad.iloc[3, 0] = "abc"
    write_dlc(bad, path)
    return silent("wrote it")


def _mode_under_umask(d, args, out, mask):
    old = os.umask(mask)
    try:
        result = cli(*args, "--out", out)
    finally:
        os.umask(old)
    if result.code != 0:
        raise CliFailed(result)
    mode, want = Path(out).stat().st_mode & 0o777, 0o666 & ~mask
    return ok(f"mode {mode:o}") if mode == want else silent(f"mode {mode:o}, want {want:o}")


def _umask(d, command, mask):
    name, args = COMMANDS[command]
    out = d.tmp("umask") / name
    return _mode_under_umask(d, args(d, out)[:-2], out, mask)


CASES = [
    *(
        case(
            f"cli triangulate --out is an input ({link})",
            lambda d, link=link: _tri_out_is_input(d, link),
            REFUSED,
            want=OK if link == "hard link" else "clear error",
        )
        for link in ("same path", "symlink", "hard link")
    ),
    case("cli lift --out is the input", _lift_out_is_input, REFUSED),
    case("cli lift --out links to the model", _lift_out_links_to_model, REFUSED),
    case("cli fit --out links to the input", _fit_out_links_to_input, REFUSED),
    case("cli calibrate cylinder --out is the floor marks", _cylinder_out_is_marks, REFUSED),
    case("cli evaluate --out is the input", _evaluate_out_is_input, REFUSED),
    case("cli lift two inputs, one --out", _lift_two_inputs_one_out, (r"\{stem\}",)),
    case(
        "cli triangulate --force keeps the old output on an error",
        _kept_on_failure,
        (r"det_bottom\.h5",),
    ),
    *(
        case(
            f"cli {command} --out in a missing folder",
            lambda d, c=command: _missing_folder(d, c),
            MISSING,
            want=OK,
        )
        for command in COMMANDS
    ),
    case("cli demo --out an existing file", _demo_out_is_file, (r"exists|--force",)),
    *(
        case(
            f"{name} into a missing folder",
            lambda d, n=name: _writer_missing_folder(d, n),
            (*MISSING, r"no_such_folder"),
            # save_model refuses a missing folder; the other writers create it.
            want="clear error" if name == "save_model" else OK,
        )
        for name in (
            "write_dlc",
            "write_dlc .csv",
            "save_model",
            "write_orthogonal_calibration",
            "write_anipose_calibration",
        )  # fmt: skip
    ),
    case("write_dlc force=False over a file", _write_dlc_exists, (r"p\.h5", r"exists")),
    case("write_dlc .txt", _write_dlc_txt, (r"p\.txt", r"\.h5|\.csv")),
    case("write_dlc text cell over an existing file", _write_dlc_text_cell, (r"numer|number|abc",)),
    *(
        case(
            f"cli triangulate output mode under umask {mask:03o}",
            lambda d, m=mask: _umask(d, "triangulate", m),
            want=OK,
        )
        for mask in (0o022, 0o002, 0o077)
    ),
    case("cli fit output mode under umask 022", lambda d: _umask(d, "fit", 0o022), want=OK),
    case(
        "cli calibrate output mode under umask 022",
        lambda d: _umask(d, "calibrate", 0o022),
        want=OK,
    ),
]


@pytest.mark.parametrize("c", params(CASES))
def test_outputs(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
