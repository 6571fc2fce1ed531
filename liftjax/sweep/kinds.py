"""The two kinds of program a sweep runs, behind one interface: fine-tuning (liftjax/sweep/programs.py,
the default) and pre-training (liftjax/sweep/pretraining_program.py, a sweep of `mode: pretrain`).
A Program says its kind by its method ("pretrain" for the second)."""

from __future__ import annotations

from liftjax.sweep import pretraining_program, programs


def _module(prog: programs.Program):
    return pretraining_program if prog.method == "pretrain" else programs


def plan(cells: list[dict], mode: str = "finetune") -> list[programs.Program]:
    """The programs of a sweep's cells, planned and checked, of the sweep's mode."""
    return (pretraining_program if mode == "pretrain" else programs).plan(cells)


def replanned(prog: programs.Program, cells: list[dict]) -> programs.Program:
    """The program planned again for its cells as `cells` now hold them (another critic kernel)."""
    if prog.method == "pretrain":
        return pretraining_program.program(prog.index, prog.cells, cells)
    return programs.program(prog.index, prog.cells, cells, prog.method)


def prepare(prog: programs.Program, cells: list[dict], progress=None, save=None):
    """The program's programs.Prepared: its host-side part and batched function."""
    return _module(prog).prepare(prog, cells, progress, save)


def critic_work(prog: programs.Program) -> float:
    """The program's InfoNCE FLOPs over all its steps."""
    return _module(prog).critic_work(prog)
