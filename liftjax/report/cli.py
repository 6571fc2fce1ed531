"""`liftjax report RESULTS_DIR [--out DIR] [--user-model FILE]`."""

from __future__ import annotations

from liftjax.report.build import build


def register(sub) -> None:
    p = sub.add_parser("report", help="figures, report.md and report.html from a sweep's results")
    p.add_argument("results", help="a `liftjax sweep` output directory (partial results work)")
    p.add_argument("--out", default=None, help="where to write (default: RESULTS/report)")
    p.add_argument("--user-model", default=None, help="JSON of `liftjax teacher eval --table --json`")
    p.set_defaults(func=_main)


def _main(args) -> int:
    out = build(args.results, args.out, args.user_model)
    print(f"wrote {out}/report.md, report.html and figures")
    return 0
