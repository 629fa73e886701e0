"""The ``sklift`` command."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


class CommandError(Exception):
    """An error reported to the user as one line, with a non-zero exit status."""


def _cmd_demo(args):
    from sklift.datasets import coverage_report, load_mouse3d, simulate_session

    mouse = load_mouse3d()
    n = 300 if args.quick else mouse.poses.shape[0]
    session = simulate_session(mouse.poses[:n], keypoints=mouse.keypoints, random_state=0)
    report = coverage_report(session)
    print(f"Simulated {n} frames of the bundled real mouse in the rig:")
    print(session.rig)
    print(
        f"Detections: {session.detections.shape[0]} frames x {session.detections.shape[1]} columns"
    )
    print(
        "Frames where some keypoint has no reliable side view: "
        f"{1 - report.loc['(all)', 'any_side']:.1%}"
    )
    return 0


def _parser():
    parser = argparse.ArgumentParser(
        prog="sklift",
        description="3D pose estimation of freely moving rodents.",
        epilog="Example: sklift demo --quick",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo",
        help="run the main job on the bundled data",
        description="Simulate the paper's 5-camera rig around the bundled real mouse.",
        epilog="Example: sklift demo --quick",
    )
    demo.add_argument("--quick", action="store_true", help="a short run")
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv=None):
    """Run the ``sklift`` command; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CommandError, FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"sklift {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
