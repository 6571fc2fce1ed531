"""results.csv's metric columns: finetune's metric names, where one is also a cell key renamed."""

from __future__ import annotations

# metrics named as a key of the cell: what the rollouts measured, beside the key's value
ACTUAL = {"b": "b_actual", "alpha": "alpha_actual"}


def column(metric: str) -> str:
    """The results.csv column (and tracked name) of a finetune metric."""
    return ACTUAL.get(metric, metric)


# what a pre-training sweep's cell reports (liftjax/sweep/pretraining_program.py)
PRETRAIN_METRICS = ("val_mae", "encoder_mae", "encoder_reward")
# what the validation rollout measures (its training losses and steps are zero: nothing trains after it)
ROLLOUT_METRICS = tuple(map(column, ("mae", "reward", "teacher_mae", "diverged", "b", "alpha")))
