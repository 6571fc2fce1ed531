"""The `liftjax` command line: one subcommand per job; `liftjax SUBCOMMAND --help` for each.

Only the chosen subcommand's module is imported (JAX, MJX and matplotlib load with it), so
`liftjax --help` and `--version` answer at once. Global flags may come before or after the
subcommand, and a subcommand's flags and positional arguments in any order (`liftjax sweep FILE
--dry-run beta=0.1`).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from liftjax import __version__

__all__ = ["COMMANDS", "main"]

# name -> (module with `configure(parser)`, one-line help)
COMMANDS = {
    "sweep": ("liftjax.sweep.cli", "run a W&B-format sweep file, its cells vmapped, one program per shape"),
    "config": ("liftjax.sweep.config_cli", "print the cells a sweep file (or key=value) resolves to, with defaults"),
    "report": ("liftjax.report.cli", "figures, report.md and report.html from a sweep's results"),
    "export": ("liftjax.report.export_cli", "a sweep's results as one row per cell (the W&B runs table's shape)"),
    "decode": ("liftjax.sweep.decode_cli", "decode a file of EMG features with a saved (fine-tuned) decoder"),
    "live": ("liftjax.live.cli", "a saved decoder on a live EMG stream (Lab Streaming Layer), and a replay source"),
    "teacher": ("liftjax.users.cli", "train or evaluate the conditioned SAC user/teacher policy"),
    "data": ("liftjax.emg.cli", "EMG datasets (Myo Armband Dataset or the synthetic stand-in)"),
    "demo": ("liftjax.demo", "roll out FetchReach with a reaching controller (no data needed)"),
}
# the subcommands that compile JAX programs: only their --help lists the global flags
COMPILING = ("sweep", "teacher", "demo", "decode", "live")
DESCRIPTION = "LIFT experiments (EMG decoder fine-tuning from a teacher) in JAX/MJX."


def _global_flags(parser: argparse.ArgumentParser, suppress: bool = False) -> None:
    """--compile-cache and --deterministic; `suppress`: absent unless given (a subcommand's copy)."""
    default = argparse.SUPPRESS if suppress else None
    parser.add_argument(
        "--compile-cache",
        metavar="DIR|off",
        default=default,
        help="where compiled programs are kept between runs (default: $LIFTJAX_COMPILE_CACHE, else "
        "$XDG_CACHE_HOME/liftjax/xla or ~/.cache/liftjax/xla); off to compile every run afresh",
    )
    parser.add_argument(
        "--deterministic",
        action="store_true",
        default=argparse.SUPPRESS if suppress else False,
        help="bit-reproducible runs on a GPU: XLA's deterministic kernels and no timing-based kernel choice "
        "(--xla_gpu_deterministic_ops=true); the CPU is deterministic already",
    )


def build_parser() -> argparse.ArgumentParser:
    """The top level: global flags, then SUBCOMMAND and its arguments (parsed by its own parser)."""
    listing = "\n".join(f"  {name:<9} {help_}" for name, (_, help_) in COMMANDS.items())
    parser = argparse.ArgumentParser(
        prog="liftjax",
        description=DESCRIPTION,
        epilog=f"subcommands:\n{listing}\n\n`liftjax SUBCOMMAND --help` for each.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"liftjax {__version__}")
    _global_flags(parser)
    parser.add_argument("command", metavar="SUBCOMMAND", choices=list(COMMANDS), help=", ".join(COMMANDS))
    parser.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return parser


def command_parser(name: str) -> argparse.ArgumentParser:
    """The subcommand's own parser (its module imported now), with the global flags as well where
    it compiles (COMPILING)."""
    module, help_ = COMMANDS[name]
    parser = argparse.ArgumentParser(prog=f"liftjax {name}", description=help_)
    if name in COMPILING:
        _global_flags(parser, suppress=True)
    importlib.import_module(module).configure(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    top = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    parser = command_parser(top.command)
    # flags and positionals in any order, where argparse allows it (not around nested actions; with
    # no positional at all, plain parsing names what is missing)
    plain = parser._subparsers is not None or all(a.startswith("-") for a in top.args)
    args = parser.parse_args(top.args) if plain else parser.parse_intermixed_args(top.args)
    args.command = top.command
    from liftjax import compile_cache, determinism
    from liftjax.errors import Interrupted, UserError

    if top.deterministic or getattr(args, "deterministic", False):
        determinism.enable()
    compile_cache.enable(getattr(args, "compile_cache", None) or top.compile_cache)
    try:
        return args.func(args)
    except UserError as e:
        print(f"liftjax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted) as e:
        kept = f": {e}" if isinstance(e, Interrupted) else ""
        print(f"\nliftjax {args.command}: interrupted{kept}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`liftjax config ... | head`): nothing left to say
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
