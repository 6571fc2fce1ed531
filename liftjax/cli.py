"""The `liftjax` command line: one subcommand per job; `liftjax SUBCOMMAND --help` for each."""

from __future__ import annotations

import argparse
import sys

from liftjax import __version__, compile_cache, demo, determinism
from liftjax.emg import cli as emg_cli
from liftjax.errors import UserError
from liftjax.report import cli as report_cli
from liftjax.sweep import cli as sweep_cli
from liftjax.users import cli as users_cli

SUBCOMMANDS = [sweep_cli, report_cli, demo, emg_cli, users_cli]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="liftjax", description="LIFT experiments (EMG decoder fine-tuning from a teacher) in JAX/MJX."
    )
    parser.add_argument("--version", action="version", version=f"liftjax {__version__}")
    parser.add_argument(
        "--compile-cache",
        metavar="DIR|off",
        default=None,
        help=f"where compiled programs are kept between runs (default: ${compile_cache.ENV}, "
        f"else {compile_cache.default_dir()}); off to compile every run afresh",
    )
    parser.add_argument(
        "--deterministic",
        action="store_true",
        help="bit-reproducible runs on a GPU: XLA's deterministic kernels and no timing-based "
        f"kernel choice ({determinism.FLAG}); the CPU is deterministic already",
    )
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    for module in SUBCOMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.deterministic:
        determinism.enable()
    compile_cache.enable(args.compile_cache)
    try:
        return args.func(args)
    except UserError as e:
        print(f"liftjax {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
