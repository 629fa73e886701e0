"""The arguments of ``sklift evaluate`` (its run: :mod:`sklift._cli._evaluate`).

The options that are settings of the evaluation default to None: the run takes those of
:class:`sklift.model_selection.ScenarioSettings` (this module is imported for ``--help``,
before the estimators), which the help texts name.
"""

from __future__ import annotations

import argparse

from sklift._cli._base import HelpFormatter, comma_list

SCENARIOS = ("xy", "xz", "xz45", "zy")
PROTOCOLS = ("paper", "blocked", "forward")

DESCRIPTION = """\
Evaluate both lifters (sklift's ViewLifter, end to end) on your 3D poses. For each viewing
scenario the view's 2D coordinates are lifted to 3D and the lifted poses are scored, on
repeated train/test splits, under three protocols:

  --protocol paper    the paper's (Sarkar et al. 2021, Table 1): shuffled chunks of the
                      temporal window (single frames for the linear model); every test
                      frame sits next to training frames, which flatters
  --protocol blocked  long contiguous held-out blocks (20 % of the frames), away from the
                      training frames by the receptive field: how a model does on a
                      stretch of recording it did not train near
  --protocol forward  train on the earlier frames of each file, test on a later stretch
                      (20 % of the frames) after a gap of the receptive field, as a lab
                      lifts the recordings it makes after training; 3 splits (2 with
                      --preset small) with expanding training sets. Judge models on it.
  --protocol both     the paper and blocked tables (the default)
  --protocol all      the three tables

Prints the training loss (dropout on, as the paper's "train") and the test MPJPE (mean ±
std over the splits) in z-units, the paper's unit, and in mm, with the error of the
mean-pose baseline (every frame lifted to the training frames' mean depth), and says in a
sentence when a model is not clearly better than it (an error above 0.8 x the baseline's).

Per keypoint: one more fit per scenario and model, trained on the earlier frames of each
file and tested on its last 20 % after a gap of the window (as --protocol forward), gives
each keypoint's test error beside the mean-pose baseline's, flags the keypoints not
clearly better than it, and the keypoints the view hardly sees: missing or filled (the
`filled` coord of `sklift triangulate`) in more than 50 % of their frames. --no-per-keypoint
skips it.

Scenarios: xy (x,y)->z bottom view; xz (x,z)->y side view; xz45 (x,z)->y rotated 45
degrees about x, a diagonal view from above; zy (z,y)->x view along the body.

POSES3D are DeepLabCut-style 3D files (x, y, z per keypoint), one recording each; chunks and
windows never cross from one file to the next, and the forward protocol splits each file in
time. --preset quick takes minutes on a CPU;
--preset paper is the paper's setting (a GPU job)."""

EXAMPLE = """\
example:
  sklift evaluate poses3d.h5 --scenarios xy,xz45 --preset quick --out table.md"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``sklift evaluate`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "evaluate",
        help="the paper's protocol on your 3D files: the lifting table",
        description=DESCRIPTION,
        epilog=EXAMPLE,
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "poses3d", nargs="+", metavar="POSES3D", help="3D pose files, one recording each"
    )
    p.add_argument(
        "--scenarios",
        type=comma_list,
        default=None,
        metavar="S1,S2,...",
        help=f"scenarios among {','.join(SCENARIOS)} (default: all)",
    )
    p.add_argument(
        "--models",
        type=comma_list,
        default=None,
        metavar="M1,M2",
        help="models among linear,temporal (default: both)",
    )
    p.add_argument(
        "--preset",
        choices=("quick", "paper", "small"),
        default=None,
        help="lifter size and training length (default: quick)",
    )
    p.add_argument(
        "--splits",
        type=int,
        default=None,
        help="repeated splits (default: the preset's; paper 10, quick 3)",
    )
    p.add_argument("--epochs", type=int, default=None, help="training epochs (override)")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: 1 for small models, else the free cores allowed)",
    )
    p.add_argument(
        "--keypoints",
        type=comma_list,
        default=None,
        metavar="K1,K2,...",
        help="keypoints to lift (default all)",
    )
    p.add_argument("--nose", default=None, help="nose keypoint (default: found by name)")
    p.add_argument("--tail", default=None, help="tail-base keypoint (default: found by name)")
    _add_protocol_options(p)
    return p


def _add_protocol_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--protocol",
        choices=(*PROTOCOLS, "both", "all"),
        default="both",
        help="the splits: the paper's shuffled chunks, long held-out blocks, training on the "
        "past and testing on a later stretch (forward), paper and blocked (both), or all three",
    )
    p.add_argument("--paper", action="store_true", help="show the paper's numbers beside ours")
    p.add_argument(
        "--no-per-keypoint",
        action="store_true",
        help="skip the per-keypoint table (one more fit per scenario and model)",
    )
    p.add_argument(
        "--random-state", type=int, default=None, help="seed of splits and networks (default: 0)"
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="FILE.md|.csv|.json",
        help="also write the table (Markdown), every split (CSV) or everything (JSON)",
    )
    p.add_argument("--force", action="store_true", help="overwrite the output")
