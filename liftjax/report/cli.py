"""`liftjax report RESULTS_DIR [--out DIR] [--user-model FILE]`."""

from __future__ import annotations

from pathlib import Path

from liftjax.errors import UserError


def configure(p) -> None:
    p.add_argument("results", help="a `liftjax sweep` output directory (partial results work)")
    p.add_argument("--out", default=None, help="where to write (default: RESULTS/report)")
    p.add_argument("--user-model", default=None, help="JSON of `liftjax teacher eval --table --json`")
    p.add_argument(
        "--paper",
        default=None,
        metavar="CSV",
        help="the paper's cells to compare with (columns noise_b, slope_k, copy_teacher_mae, lift_mae, "
        "improvement; e.g. ../shared/paper/fig3_alpha1.csv): printed and added to the report",
    )
    p.set_defaults(func=_main)


def _main(args) -> int:
    from liftjax.report.build import build  # pandas and matplotlib load here, not for --help

    try:
        out = build(args.results, args.out, args.user_model, args.paper)
    except OSError as e:  # a read-only or full file system, a folder that cannot be made
        where = e.filename or args.out or Path(args.results) / "report"
        raise UserError(f"cannot write the report at {where}: {e.strerror or e}") from e
    if args.paper:  # the comparison's tables close report.md
        md = (out / "report.md").read_text()
        print(md[md.index("## Against the paper") :])
    print(f"wrote {out}/report.md, report.html and figures")
    return 0
