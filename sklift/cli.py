"""The ``sklift`` command: calibrate, triangulate, train and apply lifters from the shell.

``sklift <command> --help`` describes each command with an example.  Every command exits
with status 0 on success, 1 with one line ``sklift <command>: error: ...`` on bad input (a
missing or unreadable file, cameras missing from the detections, an output that exists
without ``--force``, ...), and 2 on a usage error.  Outputs are written to a temporary file and
renamed, so a failed command leaves no partial file.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]

DESCRIPTION = """\
3D pose estimation of freely moving rodents (Sarkar et al. 2021), from DeepLabCut files.

Start with `sklift demo`. Run `sklift <command> --help` for each command's options and an example."""

EPILOG = """\
examples:
  sklift demo --quick
  sklift calibrate cylinder bottom=cb.h5 side1=cs1.h5 --heights 10,40,70 \\
      --floor-marks marks.csv --out calibration.json
  sklift triangulate bottom=b.h5 side1=s1.h5 --calibration calibration.json --out poses3d.h5
  sklift fit poses3d.h5 --view xy --model temporal --out lifter.joblib
  sklift lift lifter.joblib bottom.h5 --calibration calibration.json --out lifted.h5
  sklift evaluate poses3d.h5 --scenarios xy,xz45"""


def _parser():
    from sklift import __version__
    from sklift._cli import _calibrate, _demo, _evaluate, _lifting, _triangulate
    from sklift._cli._common import HelpFormatter

    parser = argparse.ArgumentParser(
        prog="sklift", description=DESCRIPTION, epilog=EPILOG, formatter_class=HelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"sklift {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _demo.add_parser(sub)
    _calibrate.add_parser(sub)
    _triangulate.add_parser(sub)
    _lifting.add_parsers(sub)
    _evaluate.add_parser(sub)
    return parser


def _one_line(exc):
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def main(argv=None):
    """Run the ``sklift`` command.

    Parameters
    ----------
    argv : list of str, default=None
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    status : int
        0 on success, 1 on an error in the input, 2 on a usage error (as argparse).

    Examples
    --------
    >>> from sklift.cli import main
    >>> main(["triangulate", "bottom=missing.h5", "--calibration", "c.json", "--out", "o.h5"])
    1
    """
    from sklift._cli._common import CommandError

    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and usage errors
        return exc.code if isinstance(exc.code, int) else 2
    command = args.command + (f" {args.kind}" if getattr(args, "kind", None) else "")
    try:
        return args.func(args)
    except (CommandError, FileNotFoundError, FileExistsError, ValueError, OSError) as exc:
        print(f"sklift {command}: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"sklift {command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
