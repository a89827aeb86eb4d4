"""The ``deepv2cd`` command line: one entry point, one module per sub-command.

Each module in :mod:`deepv2cd.commands` defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; it is found here automatically. A bad input raises ``ValueError``,
``FileNotFoundError`` or another ``OSError``; this module turns it into one line on stderr and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import __version__, commands


def _command_modules():
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"{commands.__name__}.{info.name}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="deepv2cd",
        description="DeepV2cD: camera poses, dense depth and learned uncertainty from monocular video.",
        epilog="Run 'deepv2cd <command> --help' for a command's options and an example.",
    )
    parser.add_argument("--version", action="version", version=f"deepv2cd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for module in _command_modules():
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            epilog=getattr(module, "EXAMPLE", None),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


# options whose value may start with "-" (negative numbers): argparse would read "-5,5,5,5" as an
# option of its own and fail with "expected one argument" before the value can be checked
VALUE_OPTIONS = ("--intrinsics",)


def _attach_values(argv: list[str]) -> list[str]:
    """``["--intrinsics", "-5,5,5,5"]`` -> ``["--intrinsics=-5,5,5,5"]`` (then checked as any value).

    Example:
        >>> _attach_values(["predict", "--intrinsics", "-5,5,5,5", "--out", "x"])
        ['predict', '--intrinsics=-5,5,5,5', '--out', 'x']
    """
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        value = argv[i + 1] if i + 1 < len(argv) else ""
        if arg in VALUE_OPTIONS and value.startswith("-") and not value.startswith("--"):
            out.append(f"{arg}={value}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_attach_values(list(sys.argv[1:] if argv is None else argv)))
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print(f"deepv2cd {args.command}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, ImportError) as exc:  # ImportError: an optional package, named with its pip line
        print(f"deepv2cd {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
