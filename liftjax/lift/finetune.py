"""Interactive fine-tuning for one simulated user, as one pure function (paper section 2.3).

`make_finetune(config, teacher)` returns `finetune(key, user, hparams, start) -> metrics`, pure,
jit-able and vmap-able over every argument (`batch_axes`): `user` (SimUser: beliefs k, b,
expertise alpha, the target's normalised feature bank), `hparams` (HParams: beta, lam,
copy_teacher, lr, arrays) and `start` (Start: the pre-trained params and the labelled set, whose
row count M is static). `metrics` has a leading axis of n_sessions + 1 (the sessions, then the
validation). The sessions, the step schedule (`session_steps(M)`), drift, the metrics and the
divergence rule: docs/finetune.md.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import optax
from flax import struct

from liftjax import emg, envs
from liftjax.keys import key, specs
from liftjax.lift import optim
from liftjax.lift.losses import LossConfig, finetune_loss
from liftjax.lift.networks import build, decode
from liftjax.users.policy import Policy, PolicyParams, UserType

# The divergence rule's bounds (besides non-finite values; docs/reliability.md). An intent MAE
# above 1 after fine-tuning is worse than decoding every action as 0 (whose MAE is the mean
# |intent| <= 1); the pre-trained decoder's own rollout (round 0) may be (a person unlike the
# pre-training people), which no fine-tuning caused. A mean training loss above MAX_LOSS is orders
# of magnitude beyond a healthy run's.
MAX_MAE = 1.0
MAX_LOSS = 1e6
MAX_SESSIONS = 100_000  # far past any experiment (the paper: 5); a cell plans a list per session
PROGRESS_EVERY = 100  # gradient steps between calls of make_finetune's `progress`
LOSS_KEYS = ("loss", "mi", "kl", "teacher_nll", "pt_loss", "pt_mi", "pt_kl", "sl")
# a metric of this prefix is a session's training curve (a further axis of curve_points()): the
# sweep keeps it out of results.csv and hands it to the trackers
CURVE = "curve_"


def is_curve(metric: str) -> bool:
    return metric.startswith(CURVE)


@dataclasses.dataclass(frozen=True)
class FinetuneConfig:
    robot: str = key("gripper", "FetchReach robot: gripper or arm", choices=("gripper", "arm"))
    n_sessions: int = key(5, "interactive sessions", low=1, high=MAX_SESSIONS)
    samples_per_session: int = key(2000, "env steps collected per session", low=1)
    episode_length: int = key(100, "FetchReach episode length during sessions", low=1)
    schedule: str = key(
        "upsampled",
        "gradient steps per session: upsampled (the original's: the samples upsampled "
        "to the pre-training set's size, epochs passes over that, capped at max_steps) or epochs "
        "(epochs passes over the samples' train_ratio share, capped at max_steps)",
        choices=("upsampled", "epochs"),
    )
    epochs: int = key(20, "passes per session over the training rows (see schedule)", low=1)
    max_steps: int = key(2000, "cap on gradient steps per session", low=1)
    train_ratio: float = key(0.8, "share of the samples trained on", low=1e-9, high=1.0)
    batch_size: int = key(256, "fine-tuning batch size (and the labelled batch beside it)", low=1)
    grad_clip: float | None = key(2.0, "global-norm gradient clip", low=0.0)
    aggregate: bool = key(True, "aggregate sessions (false: keep only the latest)")
    sample_intent: bool = key(True, "users sample intended actions (false: the policy mode)")
    rollout_dropout: bool = key(
        False,
        "the decoder's dropout also acts in the sessions' rollouts, validation included (the original's: "
        "its decoder is never switched to eval mode); needs dropout > 0",
    )
    noise_drift: tuple = key((0.0, 0.0), "(offset, std) Gaussian drift of b between sessions")
    alpha_drift: tuple = key((0.0, 0.0), "(offset, std) Gaussian drift of alpha between sessions")
    noise_range: tuple = key((0.0, 1.0), "bounds b drifts within")
    alpha_range: tuple = key((1.0, 3.0), "bounds alpha drifts within")
    alpha_apply_range: tuple = key(
        (0.0, 0.15), "distances to the goal (m, per dimension) over which the user's std scale rises from 1 to alpha"
    )
    curve_every: int = key(
        100,
        "gradient steps a point of each session's training curve averages (the tracked loss curves, "
        "and the intent MAE of the batch at each point's last step)",
        low=1,
    )
    finetune_infonce: bool = True  # False: copy-the-teacher only, the fine-tuning InfoNCE left out
    loss: LossConfig = LossConfig()

    def __post_init__(self):
        if self.samples_per_session % self.episode_length:
            raise ValueError(
                f"samples_per_session ({self.samples_per_session}) must be a multiple "
                f"of episode_length ({self.episode_length})"
            )

    def session_sizes(self) -> list[int]:
        """Samples available to the training after each session's rollout."""
        n = self.samples_per_session
        return [n * (s + 1) if self.aggregate else n for s in range(self.n_sessions)]

    def session_rows(self, pt_rows: int) -> list[int]:
        """Rows one epoch of each session passes over (pt_rows: the labelled pre-training set's)."""
        if self.schedule == "upsampled":
            return [max(pt_rows, n) for n in self.session_sizes()]
        return [self.train_ratio * n for n in self.session_sizes()]

    def curve_points(self) -> int:
        """Points of a session's training curve: one per curve_every steps up to max_steps."""
        return math.ceil(self.max_steps / self.curve_every)

    def session_steps(self, pt_rows: int) -> list[int]:
        """Adam steps after each session's rollout."""
        return [
            min(self.max_steps, self.epochs * math.ceil(rows / self.batch_size)) for rows in self.session_rows(pt_rows)
        ]


@struct.dataclass
class Start:
    """What every cell starts from: pre-trained params and the normalised labelled set."""

    params: dict
    pt_x: jax.Array  # (M, 8)
    pt_y: jax.Array  # (M, 3)


@struct.dataclass
class SimUser:
    """One simulated user (a leading axis on every field for a batch): the target person's
    normalised feature bank, which the EMG simulator draws from, and the traced user type.

    `bank` is one person's (features (7, n_max, 8)), or several people's stacked (P, 7, n_max, 8),
    of whom the int `person` (traced) is this user's; with one person's bank `person` may be None."""

    bank: emg.FeatureBank
    person: jax.Array | None = None

    def own_bank(self) -> emg.FeatureBank:
        """This user's person's bank (7, n_max, 8): `bank` itself, or its row `person` if stacked."""
        if self.bank.features.ndim == 3:
            return self.bank
        return jax.tree_util.tree_map(lambda x: x[self.person], self.bank)

    b: jax.Array = key(0.0, "user's believed decoder noise bias b", name="noise")
    k: jax.Array = key(0.0, "user's believed decoder noise slope k", name="noise_slope")
    alpha: jax.Array = key(
        1.0, "user expertise: std scale at the far end of alpha_apply_range (1 = teacher-like)", low=1e-9
    )


@struct.dataclass
class HParams:
    """The traced hyperparameters of a cell (arrays, a leading axis for a batch): every value of
    them shares one compiled program. Adding one: a field here (its sweep key follows) and the
    loss term that reads it (docs/sweeps.md, "Adding a hyperparameter")."""

    beta: jax.Array = key(0.5, "teacher-term weight beta", low=0.0)
    lam: jax.Array = key(0.5, "pre-training loss weight lambda", low=0.0)
    copy_teacher: jax.Array = key(False, "method: false = LIFT, true = copy-the-teacher baseline")
    lr: jax.Array = key(1e-3, "fine-tuning learning rate", low=0.0)


def hparams(**values) -> HParams:
    """HParams as float32 arrays: the given values (scalars or arrays), the others at their defaults."""
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float32), HParams(**values))


def batch_axes(cell, shared) -> tuple:
    """The batched finetune's argument tree (keys, users, hparams, start) with `cell` on every
    per-cell leaf and `shared` on the rest (the feature bank, the start): the vmap's in_axes
    (0, None) and the engine's shardings (the cells axis, replicated) alike."""
    user = SimUser(bank=shared, person=cell, **{f.name: cell for f, _ in specs(SimUser)})
    return cell, user, cell, shared


def _stats_finite(stats: dict) -> jax.Array:
    return jnp.all(jnp.asarray([jnp.isfinite(v) for v in stats.values()]))


def rollout_diverged(stats: dict, round_index) -> jax.Array:
    """Whether a rollout's metrics mark its cell diverged: any not finite, or (after the first
    session's training, round_index > 0) an intent MAE above MAX_MAE. Traced."""
    return ~_stats_finite(stats) | ((round_index > 0) & (stats["mae"] > MAX_MAE))


def _drift(key, value, drift, bounds):
    """The next session's value: a Gaussian step clipped to `bounds`; without drift, `value` as given."""
    offset, std = drift
    if offset == 0 and std == 0:
        return value
    return jnp.clip(value + offset + std * jax.random.normal(key), *bounds)


SAVE = ("sessions", "last")  # make_finetune's `save`: the parameters after every session, or the last


def _user_policy(cfg: FinetuneConfig, policy: Policy) -> Policy:
    return dataclasses.replace(policy, d_min=cfg.alpha_apply_range[0], d_max=cfg.alpha_apply_range[1])


def make_rollout(cfg: FinetuneConfig, teacher: tuple[Policy, PolicyParams]):
    """`rollout(key, params, user) -> ((obs (n, 16), x (n, 8), intended (n, 3)), stats)`: one
    session of `cfg.samples_per_session` steps, the user `user` (a SimUser with its own bank)
    acting through the decoder `params` (pure, jit-able). stats: intent MAE, reward, teacher_mae.
    `validation_key(key, cfg)` is the key finetune(key, ...) gives its validation rollout."""
    policy, teacher_params = teacher
    policy = _user_policy(cfg, policy)
    env = envs.make("FetchReach", robot=cfg.robot, episode_length=cfg.episode_length)
    decoder, _ = build(cfg.loss)
    n_envs = cfg.samples_per_session // cfg.episode_length

    def rollout(key, params, user: SimUser):
        k_reset, k_run = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k_reset, n_envs))
        utype = UserType(user.k, user.b, user.alpha)

        def step(state, key):
            k_act, k_emg = jax.random.split(key)
            k_drop = None
            if cfg.rollout_dropout and cfg.loss.dropout > 0:
                k_emg, k_drop = jax.random.split(k_emg)
            obs = state.obs
            intended = jax.vmap(lambda kk, o: policy.user_action(kk, teacher_params, o, utype, cfg.sample_intent))(
                jax.random.split(k_act, n_envs), obs
            )
            x = emg.simulate(k_emg, user.bank, intended)
            decoded = decode(decoder, params, x, k_drop)
            teacher_gap = jax.vmap(
                lambda o: jnp.abs(policy.teacher_mode(teacher_params, o) - policy.user_mode(teacher_params, o, utype))
            )(obs)
            nxt = jax.vmap(env.step)(state, decoded)
            return nxt, (obs, x, intended, decoded, teacher_gap, nxt.reward)

        _, (obs, x, intended, decoded, teacher_gap, reward) = jax.lax.scan(
            step, state, jax.random.split(k_run, cfg.episode_length)
        )
        flat = lambda v: v.reshape((-1,) + v.shape[2:])  # noqa: E731
        stats = {
            "mae": jnp.mean(jnp.abs(decoded - intended)),
            "reward": jnp.mean(reward),
            "teacher_mae": jnp.mean(teacher_gap),
        }
        return (flat(obs), flat(x), flat(intended)), stats

    return rollout


def validation_key(key, cfg: FinetuneConfig):
    """The rollout key of finetune(key, ...)'s validation round."""
    return jax.random.split(key, cfg.n_sessions + 1)[-1]


def make_session_update(cfg: FinetuneConfig, teacher: tuple[Policy, PolicyParams], capacity: int, progress=None):
    """`train_session(key, params, buf_x (capacity, 8), buf_obs (capacity, 16), n_valid, n_train,
    n_steps, hp, pt_x, pt_y, round_index, buf_a=None) -> (params, losses, diverged)`: one session's
    guarded Adam steps (LIFT's, or copy-the-teacher's by hp) on the first n_valid rows of a sample
    buffer beside the labelled pre-training set; what finetune runs after each rollout, and what a
    live session update runs on a recorded block. losses: each LOSS_KEYS mean over the finite
    steps, "steps", and the training curve: `curve_K` (cfg.curve_points(),) for each loss K, the
    mean over each curve_every steps (NaN past n_steps), and `curve_mae`, the decoder's intent
    MAE on the batch of each point's last step against buf_a (capacity, 3), the intended actions
    (NaN without them: a live session has none). `progress` as make_finetune's."""
    policy, teacher_params = teacher
    policy = _user_policy(cfg, policy)
    decoder, _ = build(cfg.loss)
    tx = optim.make(cfg.grad_clip)
    teacher_log_prob = lambda obs, a: policy.teacher_log_prob(teacher_params, obs, a)  # noqa: E731

    points, every = cfg.curve_points(), cfg.curve_every

    def train_session(key, params, buf_x, buf_obs, n_valid, n_train, n_steps, hp, pt_x, pt_y, round_index, buf_a=None):
        """n_steps guarded Adam steps on a random n_train share of the first n_valid buffer rows
        (all three traced int32 scalars, so every session runs the same compiled loop)."""
        k_perm, k_steps = jax.random.split(key)
        # a random order of the valid rows (the others sort last); its first n_train are the share
        order = jnp.argsort(jnp.where(jnp.arange(capacity) < n_valid, jax.random.uniform(k_perm, (capacity,)), 2.0))

        def batch_mae(params, rows):
            return jnp.mean(jnp.abs(decode(decoder, params, buf_x[rows]) - buf_a[rows]))

        def step(i, carry):
            params, opt_state, diverged, sums, counts, curve = carry
            k_ft, k_pt, k_loss = jax.random.split(jax.random.fold_in(k_steps, i), 3)
            rows = order[jax.random.randint(k_ft, (cfg.batch_size,), 0, n_train)]
            pt_rows = jax.random.randint(k_pt, (cfg.batch_size,), 0, pt_x.shape[0])
            ft, pt = (buf_x[rows], buf_obs[rows]), (pt_x[pt_rows], pt_y[pt_rows])
            (loss, parts), grads = jax.value_and_grad(finetune_loss, has_aux=True)(
                params, decoder, cfg.loss, teacher_log_prob, ft, pt, hp, k_loss, cfg.finetune_infonce
            )
            point = jnp.minimum(i // every, points - 1)
            last = ((i + 1) % every == 0) | (i + 1 == n_steps)  # the point's last step: unbatched (i, n_steps)
            if buf_a is not None:  # before the update, as the loss: the batch the point ends on
                mae = jax.lax.cond(last, batch_mae, lambda p, r: jnp.full((), jnp.nan), params, rows)
                curve = {**curve, "mae": curve["mae"].at[point].set(jnp.where(last, mae, curve["mae"][point]))}
            params, opt_state, finite = optim.apply(tx, params, opt_state, grads, loss, hp.lr)
            ok = {k: jnp.isfinite(v) for k, v in parts.items()}
            sums = {k: sums[k] + jnp.where(ok[k], parts[k], 0.0) for k in sums}
            counts = {k: counts[k] + ok[k] for k in counts}
            curve = {
                **curve,
                **{f"sum_{k}": curve[f"sum_{k}"].at[point].add(jnp.where(ok[k], parts[k], 0.0)) for k in LOSS_KEYS},
                **{f"n_{k}": curve[f"n_{k}"].at[point].add(ok[k]) for k in LOSS_KEYS},
            }
            if progress is not None:
                report = lambda: jax.debug.callback(progress, round_index, i + 1)  # noqa: E731
                jax.lax.cond((i + 1) % PROGRESS_EVERY == 0, report, lambda: None)
            return params, opt_state, diverged | ~finite, sums, counts, curve

        zeros = {k: jnp.zeros(()) for k in LOSS_KEYS}
        curve0 = {
            "mae": jnp.full((points,), jnp.nan),
            **{f"{part}_{k}": jnp.zeros((points,)) for part in ("sum", "n") for k in LOSS_KEYS},
        }
        params, opt_state, diverged, sums, counts, curve = jax.lax.fori_loop(
            0, n_steps, step, (params, tx.init(params), jnp.zeros((), bool), zeros, dict(zeros), curve0)
        )
        losses = {
            k: jnp.where(counts[k] > 0, sums[k] / jnp.maximum(counts[k], 1), jnp.nan) for k in LOSS_KEYS
        }  # mean over the finite steps
        curves = {
            f"{CURVE}{k}": jnp.where(curve[f"n_{k}"] > 0, curve[f"sum_{k}"] / jnp.maximum(curve[f"n_{k}"], 1), jnp.nan)
            for k in LOSS_KEYS
        }
        applied = optax.tree_utils.tree_get(opt_state, "count")  # Adam's count: the steps not skipped
        return params, {**losses, **curves, f"{CURVE}mae": curve["mae"], "steps": applied}, diverged

    return train_session


def rounds(cfg: FinetuneConfig, pt_rows: int) -> dict:
    """What each round of finetune scans over (one per session and a last one, the validation,
    whose rollout is not trained on): the buffer rows valid and trained on, the Adam steps, where
    its samples go, whether it is the validation, its index."""
    sizes = cfg.session_sizes()
    valid = sizes + sizes[-1:]
    share = (lambda n: n) if cfg.schedule == "upsampled" else (lambda n: max(1, int(cfg.train_ratio * n)))  # noqa: E731
    return {
        "n_valid": valid,
        "n_train": [share(n) for n in valid],
        "n_steps": cfg.session_steps(pt_rows) + [0],
        "start": [s * cfg.samples_per_session if cfg.aggregate else 0 for s in range(cfg.n_sessions + 1)],
        "validation": [0] * cfg.n_sessions + [1],
        "round": list(range(cfg.n_sessions + 1)),
    }


def make_finetune(cfg: FinetuneConfig, teacher: tuple[Policy, PolicyParams], progress=None, save: str | None = None):
    """`finetune` for `cfg` and the teacher (policy, its params). progress: None, or a host function
    progress(round, step) that the compiled program calls every PROGRESS_EVERY gradient steps (once
    per batch of cells, not per cell; a program with it is left out of JAX's persistent
    compilation cache). save: None, or "sessions" / "last": the metrics then hold "params" too,
    the decoder and critic parameters after each session's training (a leading axis of
    n_sessions) or after the last one's (a leading axis of 1): what the next rollout, and after
    the last session the validation, decodes with."""
    if save not in (None, *SAVE):
        raise ValueError(f"save: expected None or one of {SAVE}, got {save!r}")
    capacity = cfg.samples_per_session * (cfg.n_sessions if cfg.aggregate else 1)
    rollout = make_rollout(cfg, teacher)

    train_session = make_session_update(cfg, teacher, capacity, progress)

    def finetune(key, user: SimUser, hp: HParams, start: Start) -> dict:
        user = user.replace(bank=user.own_bank())
        pt_x, pt_y = jnp.asarray(start.pt_x), jnp.asarray(start.pt_y)
        keys = jax.random.split(key, cfg.n_sessions + 1)
        # (rollout, training, b drift, alpha drift) keys per round; the validation rolls out with its own key
        round_keys = jax.vmap(lambda k: jax.random.split(k, 4))(keys).at[-1, 0].set(validation_key(key, cfg))

        def session(carry, xs):
            params, buf_x, buf_obs, buf_a, diverged, b, alpha = carry
            k_roll, k_train, k_drift_b, k_drift_a = xs["keys"]
            here = user.replace(b=b, alpha=alpha)
            (obs, x, intended), stats = rollout(k_roll, params, here)
            diverged = diverged | rollout_diverged(stats, xs["round"])
            # the validation round writes past the last session's samples (capacity clamps it); nothing reads them
            buf_x = jax.lax.dynamic_update_slice(buf_x, x, (xs["start"], 0))
            buf_obs = jax.lax.dynamic_update_slice(buf_obs, obs, (xs["start"], 0))
            buf_a = jax.lax.dynamic_update_slice(buf_a, intended, (xs["start"], 0))
            params, losses, div = train_session(
                k_train,
                params,
                buf_x,
                buf_obs,
                xs["n_valid"],
                xs["n_train"],
                xs["n_steps"],
                hp,
                pt_x,
                pt_y,
                xs["round"],
                buf_a,
            )
            diverged = diverged | div | (losses["loss"] > MAX_LOSS)
            losses = {  # the validation trains nothing: zero losses, no curve
                k: jnp.where(xs["validation"] > 0, jnp.nan if is_curve(k) else 0, v) for k, v in losses.items()
            }
            out = {**stats, **losses, "diverged": diverged, "b": b, "alpha": alpha}
            if save == "sessions":
                out["params"] = params
            b = _drift(k_drift_b, b, cfg.noise_drift, cfg.noise_range)
            alpha = _drift(k_drift_a, alpha, cfg.alpha_drift, cfg.alpha_range)
            return (params, buf_x, buf_obs, buf_a, diverged, b, alpha), out

        init = (
            start.params,
            jnp.zeros((capacity, 8)),
            jnp.zeros((capacity, envs.fetch_reach.OBS_SIZE)),
            jnp.zeros((capacity, 3)),
            jnp.zeros((), bool),
            jnp.asarray(user.b, jnp.float32),
            jnp.asarray(user.alpha, jnp.float32),
        )
        xs = {"keys": round_keys, **{k: jnp.asarray(v, jnp.int32) for k, v in rounds(cfg, pt_x.shape[0]).items()}}
        (params, *_), metrics = jax.lax.scan(session, init, xs)
        if save == "sessions":  # the validation round trains nothing: its parameters are the last session's
            metrics["params"] = jax.tree_util.tree_map(lambda p: p[: cfg.n_sessions], metrics["params"])
        elif save == "last":
            metrics["params"] = jax.tree_util.tree_map(lambda p: p[None], params)
        return metrics

    return finetune
