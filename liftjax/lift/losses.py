"""LIFT's losses (paper eq. 3 and section 2.3), as the original implementation computes them.

For a batch, z ~ Q(.|x) by reparameterisation (a tanh-squashed sample), then
- InfoNCE: cross-entropy of the positive among [f(x_i, z_i), f(x'_j, z_i) for N negatives],
- teacher term: -log pi(z|s) (single sample) minus an entropy bonus of weight 0.01 on the
  closed-form pre-tanh Gaussian entropy of Q,
- pre-training (labelled y): prior N(z | y, sigma^2) in place of the teacher, plus the
  likelihood -log N(y | z, sigma^2), sigma = 0.2.
Fine-tuning loss = ft_loss + lambda * pt_loss, with w = entropy_weight (0.01) and
  LIFT:               ft_loss = MI + beta * (-log pi) - [beta > 0] * w * H
  copy-the-teacher:   ft_loss =          (-log pi) - w_copy * H
(the original scales its entropy weight by 1 / beta inside the beta-weighted term, so the
entropy bonus keeps weight w whatever beta is, and vanishes with the teacher at beta = 0).
w_copy is w (`copy_teacher_entropy="fixed"`) or, as the original computes it, w / beta
(`"over_beta"`: its copy-the-teacher term is not weighted by beta, its entropy weight still is
divided by it; 0 at beta = 0, where the original's is infinite).
The pre-training loss is w_mi * MI + w_kl * KL + w_sl * SL (`pt_weights`; the original's
pretrain.beta_1..3 are (1, 0.1, 1)), in pre-training and inside the lambda term alike.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import jax.scipy.stats.norm as jnorm

from liftjax.keys import key
from liftjax.lift import critic
from liftjax.lift.networks import gaussian_entropy, may_drop

ENTROPY_WEIGHT = 0.01
LABEL_SIGMA = 0.2


@dataclasses.dataclass(frozen=True)
class LossConfig:
    hidden: tuple = key((256, 256, 256), "hidden sizes of decoder and critic", pretrain="always")
    dropout: float = key(
        0.0,
        "decoder dropout rate after each hidden layer, in its training (the original's encoder: 0.1; "
        "the critic has none)",
        low=0.0,
        high=0.99,
        pretrain="off_default",
    )
    n_negatives: int = key(50, "InfoNCE negatives per row", low=1, pretrain="always")
    entropy_weight: float = key(ENTROPY_WEIGHT, "entropy bonus weight in the teacher term", low=0.0, pretrain="always")
    label_sigma: float = LABEL_SIGMA
    pt_weights: tuple = key(
        (1.0, 1.0, 1.0),
        "pre-training (MI, prior, likelihood) weights",
        names=("pretrain_mi_weight", "pretrain_kl_weight", "pretrain_sl_weight"),
        helps=tuple(
            f"weight of the {t} term in the pre-training loss (also inside the lambda term)"
            for t in ("InfoNCE", "label-prior (KL)", "label-likelihood")
        ),
        pretrain="always",
    )
    matmul_dtype: str = key(
        "float32",
        "critic matmul dtype: float32, bfloat16, or auto (a sweep's default: bfloat16 on a GPU, float32 elsewhere)",
        choices=("auto", "float32", "bfloat16"),
        sweep_default="auto",
        pretrain="always",
    )
    critic_kernel: str = key(
        "xla",
        "InfoNCE critic: xla, fused (Pallas Triton kernel; interpret mode off the GPU), mgpu (Pallas Mosaic GPU "
        "kernel: GPU only, bfloat16, hidden [256,256,256], at most 63 negatives; pre-training uses xla), or auto "
        "(a sweep's default: mgpu on a GPU where it applies, else xla)",
        choices=("auto", *critic.KERNELS),
        sweep_default="auto",
        pretrain="always",
    )
    copy_teacher_entropy: str = key(
        "fixed",
        "copy-the-teacher's entropy weight: fixed (entropy_weight) or over_beta "
        "(entropy_weight / beta, the original's; 0 at beta = 0)",
        choices=("fixed", "over_beta"),
    )
    kl_approx: str = key("logp", "teacher-term estimator: logp (single-sample -log pi, the paper's)", choices=("logp",))

    def __post_init__(self):
        critic.check(self.critic_kernel, self.hidden, self.n_negatives, self.matmul_dtype)


def sample_actions(decoder, params, x, key):
    """z (B, 3) = tanh(mean + std * eps), and log_std (B, 3); the decoder's dropout (if any) is on,
    drawn from a key of its own."""
    k_drop = None
    if may_drop(decoder.dropout):
        key, k_drop = jax.random.split(key)
    mean, log_std = decoder.apply(params, x, k_drop)
    return jnp.tanh(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)), log_std


def infonce(critic_params, cfg: LossConfig, x, z, x_neg):
    """Mean cross-entropy of the positive (column 0) among 1 + N critic logits (lift/critic/)."""
    return critic.infonce(critic_params, cfg.critic_kernel, cfg.hidden, x, z, x_neg, cfg.matmul_dtype)


def critic_flops(cfg: LossConfig, batch: int, batches: int = 2) -> float:
    """Forward + backward FLOPs of one step's InfoNCE critic over `batches` batches of `batch`
    rows (a LIFT step has two: the fine-tuning and the labelled one); the first layer counted
    per pair, as if it were not factorised."""
    h = cfg.hidden
    macs = (8 + 3) * h[0] + sum(a * b for a, b in zip(h[:-1], h[1:])) + h[-1]
    return 2 * macs * batches * batch * (cfg.n_negatives + 1) * 3


def label_nll(cfg: LossConfig, z, y):
    """-log N(z | y, s^2) per row, summed over dims. By symmetry it is also the likelihood
    term -log N(y | z, s^2); the two differ only in which argument the gradient reaches."""
    return -jnp.sum(jnorm.logpdf(z, y, cfg.label_sigma), axis=-1)


def pretrain_loss(params, decoder, cfg: LossConfig, x, y, x_neg, key):
    """Pre-training loss on labelled (x (B, 8), y (B, 3)) and its parts."""
    z, log_std = sample_actions(decoder, params["decoder"], x, key)
    mi = infonce(params["critic"], cfg, x, z, x_neg)
    nll = label_nll(cfg, z, y)
    kl = jnp.mean(nll - cfg.entropy_weight * gaussian_entropy(log_std))
    sl = jnp.mean(nll)
    w_mi, w_kl, w_sl = cfg.pt_weights
    return w_mi * mi + w_kl * kl + w_sl * sl, {"mi": mi, "kl": kl, "sl": sl}


BC_STD, BC_STD_WEIGHT = 0.5, 0.1  # the original's BCTrainer: target_std 0.5, its std term's beta 0.1


def bc_loss(params, decoder, x, y, key):
    """The original's behaviour-cloning pre-training (its pretrain.py, BCTrainer): smooth L1 (Huber,
    delta 1) of the decoder's mode tanh(mean) against the labels y, plus 0.1 x mean (std - 0.5)^2
    of the pre-tanh std; the decoder's dropout drawn from `key` where it has one."""
    mean, log_std = decoder.apply(params["decoder"], x, key if may_drop(decoder.dropout) else None)
    err = jnp.abs(jnp.tanh(mean) - y)
    mode = jnp.mean(jnp.where(err < 1.0, 0.5 * err**2, err - 0.5))
    std = jnp.mean((jnp.exp(log_std) - BC_STD) ** 2)
    return mode + BC_STD_WEIGHT * std, {"mode": mode, "std": std}


def finetune_loss(
    params, decoder, cfg: LossConfig, teacher_log_prob: Callable, ft, pt, hp, key, with_infonce: bool = True
):
    """L_ft + lambda * L_pt for a fine-tuning batch ft = (x (B, 8), obs (B, 16)) and a labelled
    batch pt = (x (B, 8), y (B, 3)); hp (finetune.HParams) holds beta, lam and copy_teacher (0/1) as arrays.
    with_infonce=False (copy-the-teacher only, which weighs it by 0) leaves out the fine-tuning
    batch's InfoNCE: the same loss and gradients, without its cost; its `mi` part is NaN."""
    k_neg, k_ft, k_pt = jax.random.split(key, 3)
    x_all = jnp.concatenate([pt[0], ft[0]])
    x_neg = x_all[jax.random.randint(k_neg, (cfg.n_negatives,), 0, x_all.shape[0])]
    pt_total, pt_parts = pretrain_loss(params, decoder, cfg, pt[0], pt[1], x_neg, k_pt)

    z, log_std = sample_actions(decoder, params["decoder"], ft[0], k_ft)
    teacher_nll = -jnp.mean(jax.vmap(teacher_log_prob)(ft[1], z))
    entropy = jnp.mean(gaussian_entropy(log_std))
    copy = hp.copy_teacher
    w_mi = 1.0 - copy
    w_teacher = copy + (1.0 - copy) * hp.beta
    beta_on = hp.beta > 0
    w_copy = (
        cfg.entropy_weight / jnp.where(beta_on, hp.beta, 1.0) * beta_on
        if cfg.copy_teacher_entropy == "over_beta"
        else cfg.entropy_weight
    )
    w_entropy = jnp.where(copy > 0, w_copy, cfg.entropy_weight * beta_on)
    ft_total = w_teacher * teacher_nll - w_entropy * entropy
    if with_infonce:
        mi = infonce(params["critic"], cfg, ft[0], z, x_neg)
        ft_total = ft_total + w_mi * mi
    else:
        mi = jnp.full((), jnp.nan)
    total = ft_total + hp.lam * pt_total
    parts = {
        "loss": total,
        "mi": mi,
        "kl": w_teacher * teacher_nll - w_entropy * entropy,
        "teacher_nll": teacher_nll,
        "pt_loss": pt_total,
        "pt_mi": pt_parts["mi"],
        "pt_kl": pt_parts["kl"],
        "sl": pt_parts["sl"],
    }
    return total, parts
