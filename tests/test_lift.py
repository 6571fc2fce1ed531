"""LIFT's networks, losses and fine-tuning (issue: LIFT as pure functions)."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from liftjax import emg, users
from liftjax.emg import pretraining_set
from liftjax.lift import losses
from liftjax.lift.finetune import FinetuneConfig, SimUser, Start, batch_axes, hparams, make_finetune
from liftjax.lift.losses import LossConfig
from liftjax.lift.networks import build, critic_pair_logits, gaussian_entropy, init_params
from liftjax.lift.pretraining import PretrainConfig, make_pretrain

KEY = jax.random.PRNGKey(0)
LOSS = LossConfig(hidden=(32, 32), n_negatives=7)


def silu(x):
    return x / (1 + np.exp(-x))


def numpy_critic(params, x, a):
    p = params["params"]["mlp"]
    h = np.concatenate([x, a], -1)
    for name in ("hidden_0", "hidden_1"):
        h = silu(h @ np.asarray(p[name]["kernel"]) + np.asarray(p[name]["bias"]))
    return (h @ np.asarray(p["out"]["kernel"]) + np.asarray(p["out"]["bias"]))[..., 0]


@pytest.fixture(scope="module")
def params():
    return init_params(KEY, LOSS)


def test_infonce_against_numpy(params):
    rng = np.random.default_rng(0)
    x, a, xn = rng.normal(size=(5, 8)), rng.uniform(-1, 1, (5, 3)), rng.normal(size=(7, 8))
    logits = np.asarray(
        critic_pair_logits(params["critic"], LOSS.hidden, jnp.asarray(x), jnp.asarray(a), jnp.asarray(xn))
    )
    ref = np.stack(
        [
            np.concatenate(
                [
                    [numpy_critic(params["critic"], x[i], a[i])],
                    [numpy_critic(params["critic"], xn[j], a[i]) for j in range(7)],
                ]
            )
            for i in range(5)
        ]
    )
    np.testing.assert_allclose(logits, ref, rtol=1e-4, atol=1e-5)
    lse = np.log(np.exp(ref).sum(1))
    expect = np.mean(lse - ref[:, 0])
    got = losses.infonce(params["critic"], LOSS, jnp.asarray(x), jnp.asarray(a), jnp.asarray(xn))
    np.testing.assert_allclose(got, expect, rtol=1e-4)


def test_kl_terms_against_numpy():
    rng = np.random.default_rng(1)
    z, y, log_std = rng.uniform(-1, 1, (4, 3)), rng.uniform(-1, 1, (4, 3)), rng.normal(size=(4, 3))
    s = 0.2
    nll = np.sum(0.5 * ((z - y) / s) ** 2 + np.log(s) + 0.5 * np.log(2 * np.pi), -1)
    np.testing.assert_allclose(losses.label_nll(LOSS, jnp.asarray(z), jnp.asarray(y)), nll, rtol=1e-5)
    ent = np.sum(log_std + 0.5 * np.log(2 * np.pi * np.e), -1)
    np.testing.assert_allclose(gaussian_entropy(jnp.asarray(log_std)), ent, rtol=1e-5)


def test_teacher_log_prob_against_numpy():
    policy = users.Policy(users.make_networks(18, (16,)))
    tparams = users.checkpoint.template({"obs_size": 18, "hidden": [16]})
    obs = jax.random.normal(KEY, (16,))
    a = jnp.array([0.2, -0.9, 0.5])
    loc, scale = map(np.asarray, policy.gaussian(tparams, obs, jnp.zeros(2)))
    u = np.arctanh(np.asarray(a))
    ref = np.sum(
        -0.5 * ((u - loc) / scale) ** 2 - np.log(scale) - 0.5 * np.log(2 * np.pi) - np.log(1 - np.asarray(a) ** 2)
    )
    np.testing.assert_allclose(policy.teacher_log_prob(tparams, obs, a), ref, rtol=1e-4)


def _batches(seed=0):
    rng = np.random.default_rng(seed)
    ft = (jnp.asarray(rng.normal(size=(16, 8)), jnp.float32), jnp.asarray(rng.normal(size=(16, 16)), jnp.float32))
    pt = (jnp.asarray(rng.normal(size=(16, 8)), jnp.float32), jnp.asarray(rng.uniform(-1, 1, (16, 3)), jnp.float32))
    return ft, pt


def _grads(params, hp, teacher_log_prob, with_infonce=True):
    decoder, _ = build(LOSS)
    ft, pt = _batches()
    return jax.value_and_grad(losses.finetune_loss, has_aux=True)(
        params, decoder, LOSS, teacher_log_prob, ft, pt, hp, KEY, with_infonce
    )


def _norm(tree):
    return float(sum(jnp.sum(jnp.abs(x)) for x in jax.tree_util.tree_leaves(tree)))


@pytest.mark.slow
def test_gradients_reach_both_networks(params):
    teacher = lambda obs, a: -jnp.sum((a - jnp.tanh(obs[:3])) ** 2)  # noqa: E731
    (_, parts), g = _grads(params, hparams(beta=0.5, lam=0.5), teacher)
    assert _norm(g["decoder"]) > 0 and _norm(g["critic"]) > 0
    assert all(np.isfinite(float(v)) for v in parts.values())
    # copy-the-teacher without the labelled term: the critic gets no gradient at all
    (_, _), g = _grads(params, hparams(lam=0.0, copy_teacher=1.0), teacher)
    assert _norm(g["critic"]) == 0.0 and _norm(g["decoder"]) > 0


def test_copy_teacher_without_infonce_is_the_same_loss(params):
    teacher = lambda obs, a: -jnp.sum((a - jnp.tanh(obs[:3])) ** 2)  # noqa: E731
    hp = hparams(lam=0.5, copy_teacher=1.0)
    (l1, p1), g1 = _grads(params, hp, teacher)
    (l2, p2), g2 = _grads(params, hp, teacher, with_infonce=False)
    np.testing.assert_allclose(float(l2), float(l1), rtol=1e-6)
    for a, b in zip(jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g2)):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-7)
    assert np.isnan(float(p2["mi"])) and np.isfinite(float(p1["mi"]))


def test_copy_teacher_entropy_over_beta(params):
    """`over_beta` (the original's): copy-the-teacher's entropy weight is entropy_weight / beta,
    so at beta = 0.5 its loss is the fixed rule's less one more 0.01 x H; 0 at beta = 0."""
    teacher = lambda obs, a: -jnp.sum((a - 0.3) ** 2)  # noqa: E731
    fixed, over = LOSS, dataclasses.replace(LOSS, copy_teacher_entropy="over_beta")
    x, obs, y = jnp.ones((8, 8)) * 0.1, jnp.zeros((8, 16)), jnp.zeros((8, 3))
    decoder, _ = build(fixed)

    def loss(cfg, beta, copy):
        return losses.finetune_loss(
            params, decoder, cfg, teacher, (x, obs), (x, y), hparams(beta=beta, lam=0.0, copy_teacher=copy), KEY
        )[0]

    _, log_std = decoder.apply(params["decoder"], x)
    h = float(jnp.mean(gaussian_entropy(log_std)))
    np.testing.assert_allclose(float(loss(over, 0.5, 1.0)), float(loss(fixed, 0.5, 1.0)) - 0.01 * h, rtol=1e-5)
    np.testing.assert_allclose(float(loss(over, 0.0, 1.0)), float(loss(fixed, 0.0, 1.0)) + 0.01 * h, rtol=1e-5)
    assert float(loss(over, 0.5, 0.0)) == float(loss(fixed, 0.5, 0.0))  # LIFT is unchanged


def test_beta_zero_leaves_teacher_out_exactly(params):
    t1 = lambda obs, a: -jnp.sum((a - 0.3) ** 2)  # noqa: E731
    t2 = lambda obs, a: 5.0 * jnp.sum(a * obs[:3])  # noqa: E731
    (l1, _), g1 = _grads(params, hparams(beta=0.0), t1)
    (l2, _), g2 = _grads(params, hparams(beta=0.0), t2)
    assert float(l1) == float(l2)
    for a, b in zip(jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g2)):
        np.testing.assert_array_equal(a, b)
    (l3, _), _ = _grads(params, hparams(beta=0.1), t2)
    assert float(l3) != float(l1)


# -- fine-tuning ------------------------------------------------------------------------

SMOKE = FinetuneConfig(
    n_sessions=2,
    samples_per_session=200,
    episode_length=50,
    epochs=20,
    max_steps=60,
    batch_size=32,
    loss=LossConfig(hidden=(32, 32), n_negatives=10),
)


@pytest.fixture(scope="module")
def setup():
    data = emg.load(None)
    split = pretraining_set.default_split(data)
    ps = pretraining_set.build(KEY, data, split, n_augment=200)
    norm = ps.normalizer
    pre, _ = jax.jit(make_pretrain(PretrainConfig(epochs=4, loss=SMOKE.loss)))(
        KEY, norm(ps.train_x), ps.train_y, norm(ps.val_x), ps.val_y
    )
    tparams, meta = users.load()
    policy = users.Policy.from_meta(meta)
    start = Start(pre, norm(ps.train_x), ps.train_y)
    ft = functools.partial(make_finetune(SMOKE, (policy, tparams)), start=start)
    bank = emg.feature_bank(data.people[split.target], normalize=norm)
    batched = jax.jit(jax.vmap(ft, in_axes=batch_axes(0, None)[:3]))
    return ft, batched, bank


N = 4  # cells of every batched call below: one compiled program for the module


def _users(bank, b, k=None, alpha=None):
    n = len(b)
    return SimUser(
        bank=bank,
        b=jnp.asarray(b, jnp.float32),
        k=jnp.asarray(k if k is not None else [0.0] * n, jnp.float32),
        alpha=jnp.asarray(alpha if alpha is not None else [1.0] * n, jnp.float32),
    )


@pytest.mark.slow
def test_vmap_over_users_equals_separate_calls(setup):
    ft, batched, bank = setup
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(N))
    u = _users(bank, [0.0, 0.5, 1.0, 0.25], [0.0, 0.5, 0.0, 1.0], [1.0, 3.0, 1.0, 3.0])
    hp = hparams(
        beta=jnp.array([0.5, 0.0, 0.5, 1.0]),
        lam=jnp.array([0.5, 0.5, 0.0, 0.0]),
        copy_teacher=jnp.array([0.0, 0.0, 1.0, 0.0]),
        lr=jnp.full(N, 1e-3),
    )
    out = batched(keys, u, hp)
    single = jax.jit(ft)
    for i in range(N):
        one = single(
            keys[i],
            SimUser(bank=bank, b=u.b[i], k=u.k[i], alpha=u.alpha[i]),
            jax.tree_util.tree_map(lambda v: v[i], hp),
        )
        for name in ("mae", "reward", "loss", "teacher_mae"):
            np.testing.assert_allclose(out[name][i], one[name], rtol=2e-4, atol=2e-5, err_msg=name)
    assert out["mae"].shape == (N, SMOKE.n_sessions + 1)


@pytest.mark.slow
def test_copy_teacher_program_without_infonce_gives_the_same_numbers(setup):
    ft, batched, bank = setup
    tparams, meta = users.load()
    policy = users.Policy.from_meta(meta)
    copy_only = functools.partial(
        make_finetune(dataclasses.replace(SMOKE, finetune_infonce=False), (policy, tparams)), start=ft.keywords["start"]
    )
    batched_copy = jax.jit(jax.vmap(copy_only, in_axes=batch_axes(0, None)[:3]))
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(N))
    u, hp = (
        _users(bank, [0.0, 1.0, 0.5, 0.25]),
        hparams(beta=jnp.full(N, 0.5), lam=jnp.full(N, 0.5), copy_teacher=jnp.ones(N), lr=jnp.full(N, 1e-3)),
    )
    want, got = batched(keys, u, hp), batched_copy(keys, u, hp)
    for name in ("mae", "reward", "teacher_mae", "loss", "kl", "pt_loss", "pt_mi"):
        np.testing.assert_allclose(got[name], want[name], rtol=1e-4, atol=1e-5, err_msg=name)
    assert np.all(np.isnan(got["mi"][:, :-1])) and np.all(np.isfinite(want["mi"]))  # not computed


@pytest.mark.slow
def test_finetuning_lowers_mae_for_misspecified_user(setup):
    _, batched, bank = setup
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(N))
    out = batched(
        keys,
        _users(bank, [1.0] * N),
        hparams(beta=jnp.full(N, 0.5), lam=jnp.full(N, 0.5), copy_teacher=jnp.zeros(N), lr=jnp.full(N, 1e-3)),
    )
    pretrained_mae = np.asarray(out["mae"][:, 0]).mean()  # session 0: the pre-trained decoder
    final_mae = np.asarray(out["mae"][:, -1]).mean()  # the validation rollout
    assert final_mae < pretrained_mae - 0.01, (pretrained_mae, final_mae)
    assert not np.any(out["diverged"])


@pytest.mark.slow
def test_diverged_cell_is_flagged_and_isolated(setup):
    _, batched, bank = setup
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(N))
    u = _users(bank, [0.5] * N)
    good = batched(
        keys, u, hparams(beta=jnp.full(N, 0.5), lam=jnp.full(N, 0.5), copy_teacher=jnp.zeros(N), lr=jnp.full(N, 1e-3))
    )
    lr = jnp.array([1e-3, 1e38, 1e-3, 1e-3])
    mixed = batched(keys, u, hparams(beta=jnp.full(N, 0.5), lam=jnp.full(N, 0.5), copy_teacher=jnp.zeros(N), lr=lr))
    assert bool(mixed["diverged"][1, -1]) and not bool(mixed["diverged"][[0, 2, 3], -1].any())
    flag = np.asarray(mixed["diverged"])
    for name, v in mixed.items():
        v = np.asarray(v, np.float32)
        if not name.startswith("curve_"):  # a curve is NaN past a session's steps by design
            assert np.all(np.isfinite(v) | flag), name  # never a silent NaN
        np.testing.assert_allclose(v[[0, 2, 3]], np.asarray(good[name])[[0, 2, 3]], rtol=1e-5, atol=1e-6, err_msg=name)


@pytest.mark.slow
def test_values_outside_the_drift_ranges_are_used_as_given_without_drift(setup):
    """b = 2 and alpha = 5 lie outside noise_range / alpha_range; with zero drift they stay as
    given in every session (they were clipped to 1 and 3 after session 0)."""
    _, batched, bank = setup
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(N))
    out = batched(
        keys,
        _users(bank, [2.0, 0.5, 2.0, 0.5], alpha=[5.0, 1.0, 5.0, 1.0]),
        hparams(beta=jnp.full(N, 0.5), lam=jnp.full(N, 0.5), copy_teacher=jnp.zeros(N), lr=jnp.full(N, 1e-3)),
    )
    np.testing.assert_array_equal(out["b"], [[2.0] * 3, [0.5] * 3] * 2)
    np.testing.assert_array_equal(out["alpha"], [[5.0] * 3, [1.0] * 3] * 2)
    # the Adam updates applied: max_steps (60) after each session, none after the validation
    np.testing.assert_array_equal(out["steps"], [[60, 60, 0]] * N)


@pytest.mark.slow
def test_divergence_beyond_the_bounds_is_flagged(setup):
    """lr = 1e6 keeps every value finite but the decoder broken (the red team's loss 2.9e20, MAE
    1.69): the rule's bounds flag it; the other cell is untouched."""
    _, batched, bank = setup
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(N))
    lr = jnp.array([1e-3, 1e6, 1e-3, 1e-3])
    out = batched(
        keys,
        _users(bank, [0.5] * N),
        hparams(beta=jnp.full(N, 0.5), lam=jnp.full(N, 0.5), copy_teacher=jnp.zeros(N), lr=lr),
    )
    assert bool(out["diverged"][1, -1]) and not bool(out["diverged"][[0, 2, 3], -1].any())


def test_session_schedule():
    """The original's schedule: each session's samples upsampled to the pre-training set's rows
    (65,179 with the real data), 20 epochs over them, capped at max_steps: 2000 in every session
    of the user-adaptation settings, 20 x ceil(65,179 / 256) = 5,100 in teacher_importance's one
    session (its max_steps of 10,000 does not bind); the schedule without upsampling beside it."""
    cfg = FinetuneConfig()
    assert cfg.schedule == "upsampled" and cfg.session_steps(65_179) == [2000] * 5
    assert dataclasses.replace(cfg, n_sessions=1, samples_per_session=10_000, max_steps=10_000).session_steps(
        65_179
    ) == [5100]
    assert dataclasses.replace(cfg, max_steps=10**6).session_steps(100) == [20 * 8, 20 * 16, 20 * 24, 20 * 32, 20 * 40]
    assert dataclasses.replace(cfg, schedule="epochs").session_steps(65_179) == [140, 260, 380, 500, 640]
    assert dataclasses.replace(cfg, aggregate=False).session_sizes() == [2000] * 5
    with pytest.raises(ValueError, match="multiple of episode_length"):
        FinetuneConfig(samples_per_session=150, episode_length=100)


def test_decoder_dropout_acts_only_with_a_key():
    """dropout > 0: the decoder's output changes with the key (a different mask each), and without
    a key it is the deterministic network, equal to the same params at dropout 0; a rate of 0 ignores
    the key."""
    from liftjax.lift.networks import Decoder

    x = jax.random.normal(jax.random.PRNGKey(0), (32, 8))
    plain, dropped = Decoder((16, 16)), Decoder((16, 16), dropout=0.1)
    p = plain.init(jax.random.PRNGKey(1), x)
    k1, k2 = jax.random.PRNGKey(2), jax.random.PRNGKey(3)
    np.testing.assert_array_equal(dropped.apply(p, x)[0], plain.apply(p, x)[0])
    np.testing.assert_array_equal(plain.apply(p, x, k1)[0], plain.apply(p, x)[0])
    a, b = dropped.apply(p, x, k1)[0], dropped.apply(p, x, k2)[0]
    assert not np.allclose(a, plain.apply(p, x)[0]) and not np.allclose(a, b)
    np.testing.assert_array_equal(a, dropped.apply(p, x, k1)[0])


def test_pretraining_keeps_the_last_epoch_when_asked():
    """pretrain_select: last returns the last epoch's parameters (the original's; its reported MAE
    is the last epoch's), best those of the best validation MAE."""
    cfg = PretrainConfig(epochs=3, batch_size=32, loss=LossConfig(hidden=(16,), n_negatives=4))
    key = jax.random.PRNGKey(0)
    x = jax.random.normal(key, (128, 8))
    y = jnp.tanh(x[:, :3])
    best, hist = make_pretrain(cfg)(key, x, y, x[:32], y[:32])
    last, hist_last = make_pretrain(dataclasses.replace(cfg, select="last"))(key, x, y, x[:32], y[:32])
    np.testing.assert_allclose(hist_last["best_val_mae"], hist["val_mae"][-1])
    np.testing.assert_allclose(hist["best_val_mae"], hist["val_mae"].min())
    decoder, _ = build(cfg.loss)
    from liftjax.lift.networks import decode

    np.testing.assert_allclose(
        jnp.mean(jnp.abs(decode(decoder, last, x[:32]) - y[:32])), hist["val_mae"][-1], rtol=1e-5
    )


def test_a_bad_pretrained_decoder_is_not_divergence_but_a_bad_fine_tuned_one_is():
    """The rollout rule: MAE 1.09 from the pre-trained decoder (round 0: a person unlike the
    pre-training people, which fine-tuning recovers from) is a measurement; after training it, or
    any non-finite metric, marks the cell diverged."""
    from liftjax.lift.finetune import rollout_diverged

    bad, fine = (
        {"mae": jnp.float32(1.09), "reward": jnp.float32(-0.02)},
        {"mae": jnp.float32(0.3), "reward": jnp.float32(-0.02)},
    )
    assert not bool(rollout_diverged(bad, 0)) and bool(rollout_diverged(bad, 1))
    assert not bool(rollout_diverged(fine, 3)) and bool(rollout_diverged({**fine, "reward": jnp.float32(jnp.nan)}, 0))
