"""`liftjax sweep FILE.yaml [key=value ...]`: run a grid as one vectorised program per shape."""

from __future__ import annotations

import json
from pathlib import Path

from liftjax.sweep.limits import INIT_TIMEOUT_S, MAX_CELLS


def configure(p) -> None:
    p.description = (
        "Run every cell of a sweep file. Cells that share shapes run as one compiled program, "
        "vmapped and sharded over local devices."
    )
    p.add_argument("file", help="sweep YAML (W&B grid format)")
    p.add_argument("overrides", nargs="*", default=[], metavar="key=value", help="fix a parameter to one value")
    p.add_argument("--out", default=None, help="output directory (default: runs/<file stem>)")
    p.add_argument("--chunk", type=int, default=None, help="cells per vmapped chunk (default: sized to memory)")
    p.add_argument("--serial", action="store_true", help="run cells one at a time through the same code")
    p.add_argument(
        "--reuse-pretrained",
        metavar="DIR",
        default=None,
        help="another sweep's output dir whose cached pre-training to use when it matches",
    )
    p.add_argument(
        "--track",
        "--log",
        dest="track",
        action="append",
        default=[],
        choices=("wandb", "tensorboard"),
        help="track each cell as a run (--log is the same flag): wandb (offline unless logged in; WANDB_MODE "
        "respected) or tensorboard (OUT/tensorboard); repeat for both",
    )
    p.add_argument("--wandb-project", default="liftjax", metavar="NAME", help="the W&B project (default: liftjax)")
    p.add_argument(
        "--progress",
        choices=("chunks", "steps"),
        default="chunks",
        help="progress in cell-steps with an ETA, moved per chunk, or also every 100 gradient steps from inside "
        "the compiled program (steps: such programs are not kept in the compilation cache)",
    )
    p.add_argument(
        "--save",
        choices=("decoders", "last-decoders"),
        default=None,
        help="also keep each cell's fine-tuned decoder (with the critic and the normaliser) after every session, "
        "or after the last only, in OUT/decoders (`liftjax decode`, liftjax.api.load_decoder); resumable",
    )
    p.add_argument(
        "--max-cells",
        type=int,
        default=MAX_CELLS,
        metavar="N",
        help=f"refuse a sweep of more cells, before building them (default {MAX_CELLS:,})",
    )
    p.add_argument("--dry-run", action="store_true", help="print cells and programs; run nothing")
    p.add_argument("--json", action="store_true", help="with --dry-run: JSON output")
    p.add_argument("--all-devices", action="store_true", help="with --dry-run: the estimate on every measured device")
    _search_flags(p)
    _multi_process_flags(p)
    p.set_defaults(func=_main)


def _search_flags(p) -> None:
    """The flags of a random or Bayesian search."""
    g = p.add_argument_group("searches (method: random or bayes)")
    g.add_argument(
        "--run-cap",
        type=int,
        default=None,
        metavar="N",
        help="cells a random or bayes search runs, in place of the file's run_cap (W&B's agent --count)",
    )
    g.add_argument(
        "--round",
        type=int,
        default=None,
        metavar="N",
        help="method: bayes: cells per round, run as one sweep (default: what fits one device)",
    )
    g.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="method: bayes: the optuna storage its trials are written to (default: sqlite in OUT/study.db)",
    )


def _multi_process_flags(p) -> None:
    """The flags of one sweep over several processes (docs/scale-out.md)."""
    multi = p.add_argument_group(
        "multi-process (docs/scale-out.md)",
        "one sweep over many processes or hosts: start the same command in each, with the coordinator "
        "from these flags, from LIFTJAX_COORDINATOR / LIFTJAX_NUM_PROCESSES / LIFTJAX_PROCESS_ID, or "
        "found in a cluster's environment (--distributed)",
    )
    multi.add_argument("--coordinator", metavar="HOST:PORT", default=None, help="process 0's address")
    multi.add_argument("--num-processes", type=int, default=None, metavar="N")
    multi.add_argument("--process-id", type=int, default=None, metavar="I", help="0 ... N-1; 0 writes the results")
    multi.add_argument("--distributed", action="store_true", help="JAX's own detection (SLURM, Open MPI, ...)")
    multi.add_argument(
        "--init-timeout",
        type=int,
        default=INIT_TIMEOUT_S,
        metavar="S",
        help=f"seconds to wait for the coordinator and the other processes (default {INIT_TIMEOUT_S})",
    )


def _main(args) -> int:
    from liftjax.sweep import distributed, sweepfile  # JAX loads here, not for --help

    distributed.initialize(
        args.coordinator, args.num_processes, args.process_id, auto=args.distributed, timeout_s=args.init_timeout
    )
    sweep = sweepfile.load(args.file, args.overrides, args.max_cells, run_cap=args.run_cap)
    if args.chunk is not None and args.chunk < 1:
        from liftjax.errors import UserError

        raise UserError("--chunk must be at least 1")
    out = Path(args.out) if args.out else Path("runs") / Path(args.file).stem
    try:
        return _run(args, sweep, out)
    except KeyboardInterrupt:
        from liftjax.errors import Interrupted

        kept = sum(1 for _ in out.rglob("chunks/*/meta.json")) if out.is_dir() else 0
        raise Interrupted(f"{kept} finished chunk(s) kept in {out}; rerun the same command to resume") from None


def _run(args, sweep, out: Path) -> int:
    from liftjax.sweep import engine

    if sweep.search is not None:
        return _search(args, sweep, out)
    if args.dry_run:
        plan = engine.dry_run(sweep)
        if args.json:
            print(json.dumps(plan))
        else:
            what = "pre-training cells" if plan["mode"] == "pretrain" else "cells"
            print(f"{plan['cells']} {what} in {len(plan['programs'])} program(s) on {', '.join(plan['devices'])}")
            for p in plan["programs"]:
                print(f"  program {p['program']}: {p['summary']}")
                if p.get("note"):
                    print(f"    note: {p['note']}")
            print(f"  {plan['cell_steps']:,} cell-steps, {plan['critic_flops'] / 1e12:,.0f} TFLOP of critic work")
            for p in plan["programs"]:
                print(
                    f"  program {p['program']}: ~{p['bytes_per_cell'] / 2**20:,.0f} MiB a cell, chunks of {p['chunk']}"
                )
            for line in _estimate_lines(plan, args.all_devices):
                print(f"  {line}")
            for n in sweep.notes:
                print(f"  note: {n}")
        return 0
    for n in sweep.notes:
        print(f"note: {n}")
    options = engine.Options(
        chunk=args.chunk,
        serial=args.serial,
        reuse_pretrained=args.reuse_pretrained,
        track=tuple(args.track),
        project=args.wandb_project,
        progress=args.progress,
        save=args.save,
    )
    info = engine.run(sweep, out, options)
    print(f"{info['cells']} cells done in {info['timings']['total_s']:.1f} s -> {out}/results.csv")
    if args.track:
        from liftjax.sweep import tracking

        for line in tracking.where(args.track, out, args.wandb_project):
            print(line)
    return 0


def _estimate_lines(plan: dict, all_devices: bool) -> list[str]:
    """The dry run's estimate lines: the device at hand's (every measured device's with
    --all-devices), or why there is none."""
    here = plan["device_kind"]
    shown = [e for e in plan["estimates"] if all_devices or e["device"] == here]
    lines = []
    for e in shown:
        src = e["source"]
        if e["end_to_end_s"] is None:
            lines.append(f"estimate on {e['device']}: none (its measured run has no program of one of these methods)")
            continue
        lines.append(
            f"estimate on {e['device']}: ~{e['end_to_end_s']:,.0f} s end to end (fine-tuning "
            f"{e['fine_tuning_s']:,.0f} s, pre-training {e['pretrain_s']:,.0f} s beside a {e['compile_s']:,.0f} s "
            f"compile), from the rates of {src['run']} (commit {src['commit']}, {src['cells']} cells, "
            f"{src['end_to_end_s']:,.0f} s)"
        )
    if not shown:
        measured = ", ".join(e["device"] for e in plan["estimates"]) or "none"
        lines.append(f"estimate: no measured run on {here} (measured: {measured}; --all-devices shows theirs)")
    return lines


def _search(args, sweep, out: Path) -> int:
    """A Bayesian search: rounds of one sweep each."""
    from liftjax.sweep import bayes, engine

    def run_round(rsweep, folder):
        # a search's rounds share the first round's pre-training where it has one and theirs is the same (unsearched)
        first = folder.parent / "r0"
        reuse = args.reuse_pretrained or (first if folder.name != "r0" and (first / "pretrained").is_dir() else None)
        options = engine.Options(chunk=args.chunk, reuse_pretrained=reuse, save=args.save)
        return engine.run(rsweep, folder, options)

    if args.dry_run:
        plan = bayes.plan(sweep, args.round)
        print(json.dumps(plan) if args.json else _search_text(plan))
        return 0
    for n in sweep.notes:
        print(f"note: {n}")
    record = bayes.search(sweep, out, run_round, args.round, storage=args.storage)
    best = record["best"]
    where = (
        "no cell finished with a finite value"
        if best is None
        else (f"best {sweep.search['metric']} {best['value']:.4f} (round {best['round']}, cell {best['cell']})")
    )
    print(f"search done: {len(record['rounds'])} rounds; {where} -> {out}/results.csv")
    if best is not None:
        print("  best parameters: " + ", ".join(f"{k}={v}" for k, v in best["params"].items()))
    print(f'  its record: {out}/{bayes.RECORD} ("best"); the study: optuna-dashboard {record["storage"]["url"]}')
    return 0


def _search_text(plan: dict) -> str:
    lines = [
        f"bayes search of {plan['metric']} ({plan['goal']}): {plan['run_cap']} cells in {plan['rounds']} round(s) "
        f"of {plan['round']}, {plan['mode']} cells"
    ]
    lines += [f"  searched: {k} {v}" for k, v in plan["space"].items()]
    lines.append(
        f"  round 1 (drawn at random; each later round from the results before it): "
        f"{plan['first_round_programs']} program(s)"
    )
    return "\n".join(lines + [f"  note: {n}" for n in plan["notes"]])
