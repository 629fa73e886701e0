"""``sklift evaluate``: the paper's protocol (Table 1) on the user's 3D files.

The arguments are in :mod:`sklift._cli._args_evaluate`.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sklift._cli._args_evaluate import PROTOCOLS
from sklift._cli._common import CommandError, Outputs, Progress, format_table
from sklift._cli._poses_in import alignment_keypoints, fill_missing, poses3d_frame, read_poses3d
from sklift._cli._report import (
    baseline_sentence,
    holdout_errors,
    input_range_notes,
    keypoint_sentences,
    keypoint_table,
)
from sklift.lifting import make_view_lifter, view_coordinates
from sklift.model_selection import PAPER_TABLE, ForwardSplit, ScenarioSettings, evaluate_scenarios
from sklift.model_selection._scenarios import protocol_requirements

if TYPE_CHECKING:
    from sklift.model_selection import ScenarioResult

__all__ = ["run"]

SCENARIO_NAMES = {"xy": "(x,y)->z", "xz": "(x,z)->y", "xz45": "(x,z)->y 45deg", "zy": "(z,y)->x"}
# What --protocol runs, in this order.
PROTOCOL_SETS = {"both": ("paper", "blocked"), "all": PROTOCOLS}
TITLES = {
    "paper": "Paper protocol (shuffled chunks of the window)",
    "blocked": "Blocked protocol (long held-out blocks, gap of the receptive field)",
    "forward": "Forward protocol (train on the earlier frames, test on a later stretch, gap of "
    "the receptive field)",
}


def run(args: argparse.Namespace) -> int:
    """``sklift evaluate``: both lifters under the protocols, on the user's 3D files."""
    outputs = Outputs()
    out = None
    if args.out is not None:
        out = outputs.check(
            args.out, force=args.force, suffixes=(".md", ".csv", ".json"), inputs=args.poses3d
        )
    settings = _settings(args)
    protocols = _check_options(args)
    per_keypoint = not args.no_per_keypoint
    progress = Progress(3 if per_keypoint else 2)
    with progress.step(f"reading {len(args.poses3d)} 3D file(s)"):
        data = _read(args)
    if data.n_filled:
        progress.write(f"      filled {data.n_filled} missing points over time")
    settings = settings.replace(nose=data.nose, tail=data.tail)
    n_fits = _check_lengths(args, settings, protocols, data.groups)
    results: dict[str, ScenarioResult] = {}
    with (
        progress.step(
            f"evaluating {len(settings.models)} model(s) on {len(settings.scenarios)} "
            f"scenario(s), {len(data.poses)} frames: {n_fits} fits"
        ),
        input_range_notes(progress.write, "sklift evaluate: note: a test set: ", limit=1),
    ):
        for protocol in protocols:
            results[protocol] = _evaluate(args, data, settings.replace(protocol=protocol))
    tables: dict[str, pd.DataFrame] = {}
    if per_keypoint:
        n_extra = len(settings.scenarios) * len(settings.models)
        with progress.step(
            f"per keypoint: {n_extra} more fit(s), on the earlier frames of each file, "
            "tested on its last 20 %"
        ):
            tables = _keypoint_tables(data, settings)
    text = _report(results, tables, paper=args.paper)
    print(text)
    if out is not None:
        _write(outputs, out, text, results, tables)
        print(f"Wrote {out}")
    return 0


# The options that are settings of evaluate_scenarios (ScenarioSettings), by setting.
_SETTING_OPTIONS = {
    "scenarios": "--scenarios",
    "models": "--models",
    "preset": "--preset",
    "n_splits": "--splits",
    "random_state": "--random-state",
    "select": "--keypoints",
}


def _settings(args: argparse.Namespace) -> ScenarioSettings:
    """The evaluation's settings from the options, each checked with its option named.

    An option left out takes the default of :class:`ScenarioSettings`; the lifter
    parameters are those of :func:`_lifter_params`.
    """
    settings = ScenarioSettings()
    for name, option in _SETTING_OPTIONS.items():
        value = getattr(args, option.lstrip("-").replace("-", "_"))
        if value is None:
            continue
        try:
            settings = ScenarioSettings.check(
                {name: value}, base=settings, caller="sklift evaluate"
            )
        except ValueError as exc:
            raise CommandError(f"{option}: {str(exc).rstrip('.')}") from exc
    # The lifter parameters' options, by their names (not max_epochs, num_threads).
    for value, option in ((args.threads, "--threads"), (args.epochs, "--epochs")):
        if value is not None and value < 1:
            raise CommandError(f"{option} must be at least 1, got {value}")
    return settings.replace(lifter_params=_lifter_params(args, settings.models))


def _check_options(args: argparse.Namespace) -> tuple[str, ...]:
    """The protocols to run; a one-line error for --splits too few for one of them."""
    protocols = PROTOCOL_SETS.get(args.protocol, (args.protocol,))
    if args.splits == 1 and "forward" in protocols:
        raise CommandError(
            "--protocol forward needs --splits of at least 2 (its training sets expand from "
            "split to split), got 1"
        )
    return protocols


@dataclass(frozen=True)
class _Data:
    """The 3D poses of the files, filled over time, and what goes with them."""

    poses: np.ndarray  # (n_frames, n_keypoints, 3)
    keypoints: list
    groups: np.ndarray  # (n_frames,): the file of each frame
    filled: np.ndarray  # (n_frames, n_keypoints): missing or filled in the file
    n_filled: int  # the points filled here, over time
    nose: str
    tail: str


def _read(args: argparse.Namespace) -> _Data:
    data = read_poses3d(args.poses3d)
    keypoints, groups, filled = data.keypoints, data.groups, data.filled
    poses, n_filled = fill_missing(data.poses, groups)
    if np.isnan(poses).any():
        raise CommandError(
            "some keypoints have no value at all in a file; drop them with --keypoints"
        )
    nose, tail = alignment_keypoints(keypoints, args.nose, args.tail)
    for k in args.keypoints or []:
        if k not in keypoints:
            raise CommandError(f"unknown keypoint {k!r}; the files have {keypoints}")
    return _Data(poses, keypoints, groups, filled, n_filled, nose, tail)


def _lifter_params(args: argparse.Namespace, models: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Per model, the lifter parameters the options override (epochs, threads)."""
    params: dict[str, dict[str, Any]] = {}
    for model in models:
        params[model] = {}
        if args.epochs is not None:
            params[model]["max_epochs"] = args.epochs
        if args.threads is not None:
            params[model]["num_threads"] = args.threads
    return params


def _check_lengths(
    args: argparse.Namespace,
    settings: ScenarioSettings,
    protocols: tuple[str, ...],
    groups: np.ndarray,
) -> int:
    """Every file is long enough for the protocols; -> the number of fits they make."""
    lengths = np.bincount(groups)
    n_fits = 0
    for protocol in protocols:
        try:
            repeats, needed, why = protocol_requirements(settings.replace(protocol=protocol))
        except ValueError as exc:
            raise CommandError(str(exc)) from exc
        n_fits += repeats * len(settings.scenarios) * len(settings.models)
        # One file is one sequence; the forward protocol splits each of several files.
        short: np.ndarray | list[bool]
        short = lengths < needed if protocol == "forward" or len(lengths) == 1 else []
        if np.any(short):
            i = int(np.argmax(short))
            raise CommandError(
                f"{str(args.poses3d[i])!r} has {lengths[i]} frame(s); sklift evaluate "
                f"--protocol {protocol} --preset {settings.preset} needs at least {needed} frames "
                f"per file ({why})"
            )
    return n_fits


def _evaluate(args: argparse.Namespace, data: _Data, settings: ScenarioSettings) -> ScenarioResult:
    try:
        return evaluate_scenarios(
            data.poses,
            data.keypoints,
            groups=data.groups if len(args.poses3d) > 1 else None,
            settings=settings,
        )
    except ValueError as exc:
        raise CommandError(str(exc)) from exc


def _report(
    results: dict[str, ScenarioResult], tables: dict[str, pd.DataFrame], *, paper: bool
) -> str:
    """The printed text: each protocol's table and sentences, then the per-keypoint tables."""
    reference = PAPER_TABLE if paper else None
    parts: list[str] = []
    for protocol, result in results.items():
        title = TITLES[protocol]
        markdown = result.to_markdown(units=("z", "mm"), reference=reference)
        summ = result.summary
        baseline = summ[("test_error_mean_pose", "mean")].groupby(level=0).mean()
        lines = ", ".join(f"{s} {v:.2f} mm" for s, v in baseline.items())
        verdicts = [
            baseline_sentence(
                f"{scenario} {model}",
                float(summ.loc[(scenario, model), ("test_error", "mean")]),
                float(summ.loc[(scenario, model), ("test_error_mean_pose", "mean")]),
            )
            for scenario, model in summ.index
        ]
        parts.append(
            f"{title}\n\n{markdown}\n\nMean-pose baseline (test): {lines}\n" + "\n".join(verdicts)
        )
    for scenario, table in tables.items():
        parts.append(
            f"Per keypoint, {SCENARIO_NAMES.get(scenario, scenario)}: test error on the last "
            "20 % of each file (trained on the earlier frames, a gap of the window between), "
            "beside the mean-pose baseline (each keypoint at its mean training depth); "
            "filled %: frames where the file's point is missing or filled\n\n"
            f"{format_table(table)}\n\n" + "\n".join(keypoint_sentences(table, scenario))
        )
    return "\n\n".join(parts)


def _write(
    outputs: Outputs,
    out: Path,
    text: str,
    results: dict[str, ScenarioResult],
    tables: dict[str, pd.DataFrame],
) -> None:
    """The table (.md), every split (.csv) or everything (.json), whole or not at all."""
    with outputs.atomic_path(out) as tmp:
        if out.suffix.lower() == ".md":
            tmp.write_text(text + "\n")
        elif out.suffix.lower() == ".csv":
            pd.concat([r.splits for r in results.values()]).to_csv(tmp, index=False)
        else:
            payload = {p: r.to_dict() for p, r in results.items()}
            if tables:
                payload["per_keypoint"] = {
                    scenario: table.to_dict(orient="index") for scenario, table in tables.items()
                }
            tmp.write_text(json.dumps(payload, indent=1, default=str) + "\n")


def _keypoint_tables(data: _Data, settings: ScenarioSettings) -> dict[str, pd.DataFrame]:
    """Per scenario, :func:`~sklift._cli._report.keypoint_table` of one forward split.

    Each model trains on the earlier frames of each file and is tested on its last 20 %,
    after a gap of the largest window (:class:`~sklift.model_selection.ForwardSplit`).
    """
    poses, keypoints, groups, filled = data.poses, data.keypoints, data.groups, data.filled
    nose, tail, select = data.nose, data.tail, settings.select
    params = settings.lifter_params or {}
    if select:
        index = [keypoints.index(k) for k in select]
        poses, filled, keypoints = poses[:, index], filled[:, index], list(select)
    Y = poses3d_frame(poses, keypoints)
    tables: dict[str, pd.DataFrame] = {}
    for scenario in settings.scenarios:
        X: Any  # a DataFrame, as Y is (view_coordinates is typed DataFrame or ndarray)
        X = view_coordinates(Y, scenario, nose=nose, tail=tail)
        models = {
            m: make_view_lifter(
                scenario,
                m,
                preset=settings.preset,
                nose=nose,
                tail=tail,
                random_state=settings.random_state,
                verbose=0,
                **params[m],
            )
            for m in settings.models
        }
        gap = max(int(e.get_params().get("lifter__window", 1)) for e in models.values())
        try:
            cv = ForwardSplit(n_splits=2, test_size=0.2, gap=gap)  # the last split: the last 20 %
            *_, (train, test) = cv.split(X, None, groups)
        except ValueError as exc:
            raise CommandError(
                f"per keypoint: {str(exc).rstrip('.')}; pass --no-per-keypoint to skip it"
            ) from exc
        errors: dict[str, np.ndarray]
        baseline: Any  # an array once a model is scored (settings.models is never empty)
        errors, baseline = {}, None
        for name, model in models.items():
            try:
                model.fit(X.iloc[train], Y.iloc[train], groups=groups[train])
            except ValueError as exc:
                raise CommandError(str(exc)) from exc
            errors[name], baseline = holdout_errors(model, X, Y, train, test, groups)
        tables[scenario] = keypoint_table(keypoints, errors, baseline, filled[test].mean(axis=0))
    return tables
