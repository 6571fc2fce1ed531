"""The original LIFT's W&B sweep files in liftjax's terms: its parameter names (ALIASES), the
names its config lacks (NO_FIELD) or that mean nothing here (NO_EQUIVALENT, refused with what they
meant) and its scripts (`program:`, SCRIPTS: the keys each fixes and the mode it runs in).
Documented in docs/sweeps.md.
"""

from __future__ import annotations

from pathlib import Path

from liftjax.errors import UserError
from liftjax.sweep import schema

# The original LIFT's names -> liftjax's (documented in docs/sweeps.md).
ALIASES = {
    "mi.beta_2": "beta",
    "mi.pt_weight": "lam",
    "mi.only_copy_teacher": "copy_teacher",
    "mi.lr": "lr",
    "mi.num_sessions": "n_sessions",
    "mi.n_steps_rollout": "samples_per_session",
    "mi.max_steps": "max_steps",
    "mi.epochs": "epochs",
    "mi.batch_size": "batch_size",
    "mi.num_neg_samples": "n_negatives",
    "mi.aggregate_data": "aggregate",
    "mi.entropy_beta": "entropy_weight",
    "mi.train_ratio": "train_ratio",
    "mi.kl_approx_method": "kl_approx",
    "pretrain.epochs": "pretrain_epochs",
    "pretrain.lr": "pretrain_lr",
    "pretrain.batch_size": "pretrain_batch_size",
    "pretrain.num_augmentation": "n_augment",
    "pretrain.beta_1": "pretrain_mi_weight",
    "pretrain.beta_2": "pretrain_kl_weight",
    "pretrain.beta_3": "pretrain_sl_weight",
    "gradient_clip_val": "grad_clip",
    "teacher.max_eps_steps": "episode_length",
    "encoder.dropout": "dropout",
    "encoder.hidden_size": "hidden_size",
    "encoder.n_layers": "n_layers",
    "pretrain.augmentation_distribution": "augment_distribution",
}
# The original's names its config lacks (pydantic dropped them, so its runs ignored them): read and ignored.
NO_FIELD = {
    "mi.beta_3": "the original's MIConfig has no such field, so its runs ignored it (pre-training's: pretrain.beta_3)",
    "pretrain.window_increment": "the original's PretrainConfig has no such field, so its runs kept its windows "
    "(200 samples, overlap 150: hop 50), as liftjax's are",
}
# The original's names with no liftjax key that means the same, and what to do instead.
_LOGGING = "logging is a flag here: liftjax sweep FILE --track wandb (or tensorboard)"
_FIXED_NETS = "liftjax's decoder and critic are SiLU MLPs; their sizes are `hidden` (or hidden_size, n_layers)"
NO_EQUIVALENT = {
    "mi.beta_1": "the original's fine-tuning InfoNCE weight: liftjax weighs it 1 (LIFT) or 0 (copy_teacher)",
    "mi.ft_weight": "the original's fine-tuning loss weight: liftjax's is 1 (lam weighs the pre-training loss)",
    "mi.sl_sd": "the label likelihood's std is fixed at 0.2 (liftjax.lift.losses.LABEL_SIGMA)",
    "mi.random_pertube_prob": "liftjax's users do not perturb their actions at random",
    "mi.action_noise": "liftjax's users add no action noise besides their (k, b) beliefs",
    "mi.activation": _FIXED_NETS,
    "encoder.activation": _FIXED_NETS,
    "encoder.noise": "the original's encoder config has no such field, so its runs kept b at its default (the file's "
    "own FIXME says so); the user's believed bias is `noise`",
    "encoder.noise_slope": "the original's encoder config has no such field, so its runs kept k at its default; the "
    "user's believed slope is `noise_slope`",
    "encoder.alpha": "the original's encoder config has no such field, so its runs kept alpha at its default; the "
    "user's expertise is `alpha`",
    "pretrain.train_ratio": "the pre-training split is by person: validation people (`validation`)",
    "pretrain.train_subset": "the pre-training set is the recordings and their augmentations (fixed)",
    "pretrain.target_std": "only the original's behaviour-cloning trainer reads it; liftjax has none",
    "use_wandb": _LOGGING,
    "wandb_mode": _LOGGING + " (W&B's own WANDB_MODE is respected)",
    "project_name": _LOGGING + " (--wandb-project NAME)",
}
# The original's names with no liftjax key, accepted at the one value liftjax has (a note says so).
AT_LIFTJAX_VALUE = {"mi.beta_1": 1.0, "mi.ft_weight": 1.0}
# the original's scripts (a file's `program:`): the keys each fixes, and the pre-training ones' mode
SCRIPTS = {
    "train_mi_iter.py": {},
    "train_mi.py": {"n_sessions": 1},
    "pretrain.py": {"pretrain_loss": "bc"},
    "pretrain_mi.py": {},
}
PRETRAIN_SCRIPTS = ("pretrain.py", "pretrain_mi.py")


def canonical(name: str) -> str:
    """liftjax's key for a name of a sweep file (its own or the original's), or UserError with a
    hint that names a key meaning the same, or none."""
    if name in schema.KEYS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    if name in NO_EQUIVALENT:
        raise UserError(f"unknown parameter {name!r}: {NO_EQUIVALENT[name]}")
    raise schema.unknown_key(name, list(schema.KEYS) + list(ALIASES))


def parameter_keys(specs: dict, notes: list[str], problems) -> dict:
    """{the file's parameter name: its canonical key}; parameters liftjax has no field for (or
    that hold liftjax's own value) are noted and dropped from `specs`."""
    keys = {}
    for full in list(specs):
        if full in NO_FIELD:
            notes.append(f"{full}: read and ignored ({NO_FIELD[full]})")
            del specs[full]
            continue
        if full in AT_LIFTJAX_VALUE and specs[full] == {"value": AT_LIFTJAX_VALUE[full]}:
            notes.append(f"{full}: {AT_LIFTJAX_VALUE[full]}, liftjax's own ({NO_EQUIVALENT[full]})")
            del specs[full]
            continue
        key = problems.check(canonical, full)
        if key is None:
            continue
        if key in keys.values():
            problems.append(f"{full}: the parameter {key!r} is given twice (under two of its names)")
        keys[full] = key
    return keys


def program_mode(program) -> str | None:
    """The mode the original's script `program` runs in (pretrain for its pre-training scripts), or None."""
    name = None if program is None else Path(str(program)).name
    if name not in SCRIPTS:
        return None
    return "pretrain" if name in PRETRAIN_SCRIPTS else "finetune"


def script(program, keys: dict, specs: dict, notes: list, problems) -> tuple[dict, str]:
    """(the keys the original's script fixes (train_mi.py: one session), the mode it runs in), or a problem."""
    mode = program_mode(program)
    if mode is None:
        if program is not None:
            notes.append(
                f"program: {program!r} read and ignored (the original's scripts liftjax runs: {', '.join(SCRIPTS)})"
            )
        return {}, "finetune"
    fixed = SCRIPTS[Path(str(program)).name]
    for key, value in fixed.items():
        given = [full for full, k in keys.items() if k == key]
        values = specs[given[0]].get("values", [specs[given[0]].get("value")]) if given else [value]
        if values != [value]:
            problems.append(f"program {program!r} runs {key} = {value}; the file asks {given[0]}: {values}")
    what = ", ".join(f"{k} = {v}" for k, v in fixed.items())
    if mode == "pretrain":
        what = ", ".join(filter(None, ["a pre-training sweep", what]))
    notes.append(f"program: {program!r}" + (f" ({what})" if what else ""))
    return fixed, mode
