"""The conditioned SAC policy: training, checkpoints, the teacher bar and the user model."""

import json
import shutil

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from liftjax import envs
from liftjax.errors import UserError
from liftjax.users import checkpoint, sac
from liftjax.users.evaluate import evaluate
from liftjax.users.policy import STD_FLOOR, Policy, UserType, make_networks
from liftjax.users.teachers import eval_table

KEY = jax.random.PRNGKey(0)
TEACHER = UserType(jnp.zeros(()), jnp.zeros(()), jnp.ones(()))


@pytest.fixture(scope="module")
def shipped():
    params, meta = checkpoint.load()
    return params, meta, Policy.from_meta(meta)


@pytest.fixture(scope="module")
def short_training():
    cfg = sac.SACConfig(
        total_env_steps=6000,
        n_envs=16,
        updates_per_step=16,
        random_steps=1000,
        hidden=(64, 64),
        replay_size=20000,
        batch_size=128,
        episode_length=50,
        z_range=(0.0, 0.0),
    )
    train, init = sac.make_train(cfg)
    ts, metrics = jax.jit(train)(KEY)
    return cfg, init(KEY), ts


@pytest.mark.slow
def test_short_training_improves_return(short_training):
    cfg, ts0, ts = short_training
    policy = Policy(make_networks(18, cfg.hidden))
    env = envs.UserNoise(envs.make("FetchReach", episode_length=50))
    ev = jax.jit(lambda p: evaluate(policy, p, env, KEY, TEACHER, jnp.zeros(2), 100, False))
    before, after = ev(ts0.policy()), ev(ts.policy())
    assert float(after["return"]) > float(before["return"]) + 5.0
    assert float(after["final_distance"]) < float(before["final_distance"]) / 2


def test_checkpoint_round_trip_exact(short_training, tmp_path):
    cfg, _, ts = short_training
    meta = {"robot": "gripper", "obs_size": 18, "hidden": list(cfg.hidden)}
    checkpoint.save(tmp_path / "ck", ts.policy(), meta)
    params, meta2 = checkpoint.load(tmp_path / "ck", robot="gripper")
    for a, b in zip(jax.tree_util.tree_leaves(ts.policy()), jax.tree_util.tree_leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert meta2["hidden"] == [64, 64] and "versions" in meta2


def test_bad_checkpoints(short_training, tmp_path):
    cfg, _, ts = short_training
    good = checkpoint.save(
        tmp_path / "good", ts.policy(), {"robot": "gripper", "obs_size": 18, "hidden": list(cfg.hidden)}
    )
    with pytest.raises(UserError, match="teacher checkpoint not found: .*missing"):
        checkpoint.load(tmp_path / "missing")
    with pytest.raises(UserError, match="trained for robot 'gripper', not 'arm'"):
        checkpoint.load(good, robot="arm")
    with pytest.raises(UserError, match="expects 18-d observations, not 16"):
        checkpoint.load(good, obs_size=16)
    bad_meta = shutil.copytree(good, tmp_path / "bad_meta")
    (bad_meta / "meta.json").write_text("{not json")
    with pytest.raises(UserError, match="corrupt meta.json"):
        checkpoint.load(bad_meta)
    bad_params = shutil.copytree(good, tmp_path / "bad_params")
    for f in (bad_params / "params").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"garbage")
    with pytest.raises(UserError, match="cannot restore params"):
        checkpoint.load(bad_params)
    wrong_shape = shutil.copytree(good, tmp_path / "wrong_shape")
    meta = json.loads((wrong_shape / "meta.json").read_text())
    (wrong_shape / "meta.json").write_text(json.dumps({**meta, "hidden": [32]}))
    with pytest.raises(UserError, match="cannot restore params"):
        checkpoint.load(wrong_shape)


def test_cli_missing_checkpoint_exit_2(tmp_path, capsys):
    from liftjax.cli import main

    assert main(["teacher", "eval", "--checkpoint", str(tmp_path / "none"), "--episodes", "2"]) == 2
    assert "none" in capsys.readouterr().err


@pytest.mark.slow
def test_log_prob_and_variance_scaling():
    policy = Policy(make_networks(18, (64, 64)), d_min=0.0, d_max=0.15)
    params = checkpoint.template({"obs_size": 18, "hidden": [64, 64]})  # untrained, unit normaliser
    obs = envs.make("FetchReach").reset(KEY).obs
    a = jnp.array([0.3, -0.7, 0.05])
    ref = policy.distribution(params, obs, jnp.zeros(2)).log_prob(a)
    np.testing.assert_allclose(policy.teacher_log_prob(params, obs, a), ref, rtol=1e-4)
    # rho: 1 at d_min, alpha at d_max or more, linear in between
    o = jnp.zeros(16).at[13:16].set(jnp.array([0.0, 0.075, 0.3]))
    np.testing.assert_allclose(policy.variance_scale(o, 3.0), [1.0, 2.0, 3.0], rtol=1e-6)
    # user samples have std rho * sigma around the mode (pre-tanh)
    user = UserType(jnp.asarray(0.5), jnp.asarray(0.5), jnp.asarray(2.0))
    loc, scale = policy.gaussian(params, o, jnp.array([0.5, 0.5]))
    draws = jax.vmap(lambda k: policy.user_action(k, params, o, user))(jax.random.split(KEY, 20000))
    rho = policy.variance_scale(o, 2.0)
    np.testing.assert_allclose(rho, [1.0, 1.5, 2.0], rtol=1e-6)
    np.testing.assert_allclose(jnp.arctanh(jnp.clip(draws, -0.9999999, 0.9999999)).std(0), scale * rho, rtol=0.05)
    np.testing.assert_allclose(policy.user_mode(params, o, user), jnp.tanh(loc), rtol=1e-6)
    assert isinstance(policy.distribution(params, obs, jnp.zeros(2)), distrax.Transformed)


def test_normaliser_leaves_out_dimensions_training_never_varied(shipped):
    """The finger entries (3, 4, 8, 9) are always 0 in liftjax's env, so the teacher's normaliser
    has std 1e-6 there; Gymnasium-Robotics reports ~4e-4. Those values must not move the policy
    (without the floor they sit 400 std from the mean and saturate every action)."""
    params, meta, policy = shipped
    fingers = jnp.array([3, 4, 8, 9])
    std = np.asarray(params.normalizer.std)[:16]
    assert np.all(std[np.asarray(fingers)] < STD_FLOOR) and std[std > STD_FLOOR].min() > 10 * STD_FLOOR
    obs = envs.make("FetchReach").reset(KEY).obs
    for value in (4e-4, -3e-3, 0.5):
        odd = obs.at[fingers].set(value)
        np.testing.assert_array_equal(policy.teacher_mode(params, odd), policy.teacher_mode(params, obs))
        np.testing.assert_array_equal(
            policy.teacher_log_prob(params, odd, jnp.full(3, 0.1)),
            policy.teacher_log_prob(params, obs, jnp.full(3, 0.1)),
        )
    # a varying dimension still moves it
    assert not np.allclose(policy.teacher_mode(params, obs.at[13].add(0.05)), policy.teacher_mode(params, obs))


@pytest.mark.slow
def test_shipped_teacher_quality(shipped):
    """The bar: success >= 0.95 and final distance < 0.02 m over 50-step episodes, the teacher
    acting with its mode (deterministic evaluation, as the LIFT prior's decoded action)."""
    params, meta, policy = shipped
    env = envs.UserNoise(envs.make("FetchReach", robot=meta["robot"], episode_length=50))
    m = jax.jit(lambda k: evaluate(policy, params, env, k, TEACHER, jnp.zeros(2), 200, False))(KEY)
    assert float(m["success_rate"]) >= 0.95
    assert float(m["final_distance"]) < 0.02


@pytest.mark.slow
def test_user_teacher_mae_grows_with_b(shipped):
    params, meta, policy = shipped
    env = envs.UserNoise(envs.make("FetchReach", robot=meta["robot"], episode_length=50))
    rows = eval_table(policy, params, env, KEY, 32, 1.0, jnp.zeros(2), False)
    mae = {r["b"]: r["teacher_mae"] for r in rows if r["k"] == 0.0}
    bs = sorted(mae)
    assert mae[bs[0]] < 0.05  # the teacher is the user with z = 0
    assert all(mae[hi] > mae[lo] for lo, hi in zip(bs, bs[1:]))


def test_sac_settings_are_the_originals_and_a_checkpoint_carries_its_min_std(short_training):
    """SACConfig's defaults are the original's (torchrl) SAC settings; the policy's std floor is
    the checkpoint's own (0.001, brax's, for one that predates the key), in acting and training alike."""
    d = sac.SACConfig()
    assert (d.target_entropy, d.min_std, d.grad_clip, d.episode_length) == (-3.0, 0.1, 1.0, 50)
    _, _, ts = short_training
    obs = jnp.zeros(16)
    for meta, floor in (({"config": {"min_std": 0.1}}, 0.1), ({"config": {}}, 0.001)):
        policy = Policy.from_meta({"obs_size": 18, "hidden": [64, 64], **meta})
        assert policy.min_std == floor
        assert policy.networks.parametric_action_distribution._min_std == floor
        params = ts.policy().replace(policy=jax.tree_util.tree_map(lambda v: v * 0 - 100.0, ts.policy().policy))
        _, scale = policy.gaussian(params, obs, jnp.zeros(2))  # softplus(-huge) = 0: the floor alone
        np.testing.assert_allclose(np.asarray(scale), floor, rtol=1e-6)


def test_shipped_teachers_load_by_name():
    """teacher: original and brax name the shipped checkpoints (null is brax's); the original-settings
    teacher acts with its minimum std of 0.1."""
    assert checkpoint.resolve(None) == checkpoint.resolve("brax") == checkpoint.DEFAULT
    _, meta = checkpoint.load("original", robot="gripper")
    assert meta["config"]["min_std"] == 0.1 and meta["config"]["target_entropy"] == -3.0
    assert Policy.from_meta(meta).min_std == 0.1


def test_biased_softplus_is_the_originals_std_mapping():
    """std = max(softplus(x + inv_softplus(0.99)) + 0.01, 0.1): 1.0 at x = 0, the floor a clamp
    (no gradient below it), where brax's softplus(x) + 0.1 keeps a gradient."""
    biased = make_networks(18, (8,), 0.1, "biased_softplus").parametric_action_distribution
    brax = make_networks(18, (8,), 0.1, "softplus").parametric_action_distribution
    raw = jnp.array([0.0, -8.0, 2.0])
    params = jnp.concatenate([jnp.zeros(3), raw])
    expect = np.maximum(np.log1p(np.exp(np.asarray(raw) + np.log(np.expm1(0.99)))) + 0.01, 0.1)
    np.testing.assert_allclose(biased.create_dist(params).scale, expect, rtol=1e-6)
    assert abs(float(biased.create_dist(params).scale[0]) - 1.0) < 1e-6
    grad = jax.grad(lambda p: biased.create_dist(p).scale.sum())(params)[3:]
    assert float(grad[1]) == 0.0 and float(grad[0]) > 0
    assert float(jax.grad(lambda p: brax.create_dist(p).scale.sum())(params)[4]) > 0


def test_sac_variants_train_in_one_program(tmp_path):
    """The traced user-model differences (normaliser, truncation) vary within one program; the
    static ones (std mapping, collection) hold for all of its runs; each checkpoint's config says
    its own values and loads into the policy it was trained as."""
    from liftjax.users.policy import BiasedSoftplusTanh
    from liftjax.users.teachers import train

    cfg = sac.SACConfig(
        total_env_steps=96,
        n_envs=4,
        updates_per_step=2,
        collect_steps=3,
        random_steps=24,
        hidden=(16,),
        replay_size=512,
        batch_size=16,
        std_mapping="biased_softplus",
    )
    variants = {"norm": {}, "raw": {"normalize_observations": False, "bootstrap_truncation": True}}
    records = train(cfg, tmp_path, seed=3, n_seeds=1, variants=variants)
    assert [r["variant"] for r in records] == ["norm", "raw"]
    assert records[0]["grad_steps"] == ((96 // 4 - 24 // 4) // 3) * 3 * 2
    for name, normalized in (("norm", True), ("raw", False)):
        params, meta = checkpoint.load(tmp_path / name / "seed_3")
        assert meta["config"]["normalize_observations"] is normalized
        assert meta["config"]["bootstrap_truncation"] is (not normalized)
        assert meta["config"]["collect_steps"] == 3 and meta["config"]["std_mapping"] == "biased_softplus"
        assert isinstance(Policy.from_meta(meta).networks.parametric_action_distribution, BiasedSoftplusTanh)
        at_init = np.allclose(params.normalizer.mean, 0) and np.allclose(params.normalizer.std, 1)
        assert at_init is (not normalized)  # raw: the networks read the observation as it is
    with pytest.raises(UserError, match="std_mapping cannot vary"):
        train(cfg, tmp_path / "bad", variants={"x": {"std_mapping": "softplus"}})


def test_teacher_train_preset_original_sets_each_difference():
    """`teacher train --preset original` takes the original's value of every user-model key;
    a flag given beside it wins."""
    import argparse

    from liftjax.users.cli import add_sac_arguments, sac_config

    p = argparse.ArgumentParser()
    add_sac_arguments(p)
    cfg = sac_config(p.parse_args(["--preset", "original"]))
    assert (cfg.normalize_observations, cfg.std_mapping, cfg.bootstrap_truncation) == (False, "biased_softplus", True)
    assert (cfg.n_envs, cfg.collect_steps, cfg.updates_per_iteration) == (1, 1000, 1000)
    cfg = sac_config(p.parse_args(["--preset", "original", "--envs", "8", "--collect-steps", "125"]))
    assert (cfg.n_envs, cfg.updates_per_step, cfg.updates_per_iteration) == (8, 8, 1000)
    assert sac_config(p.parse_args([])) == sac.SACConfig()
    assert sac_config(p.parse_args(["--normalize-observations", "off"])).normalize_observations is False
    with pytest.raises(UserError, match="--collect-steps"):
        sac_config(p.parse_args(["--collect-steps", "0"]))


def test_user_model_tables(shipped, tmp_path, capsys):
    """The two target tables: the policy std over the notebook's 8 x 8 believed (b, k) and the
    Fig. 5 misspecification over 5 x 5, in the original's CSV layout; the teacher's own cell
    (b = k = 0) is misspecified by exactly 0; `teacher tables` writes both and compares."""
    import csv

    from liftjax.cli import main
    from liftjax.users.teachers import TableProtocol, compare_std, make_tables, table_rows

    params, meta, policy = shipped
    tables = jax.jit(make_tables(policy, meta["robot"], TableProtocol(episodes=2, episode_length=6)))(params, KEY)
    assert tables["policy_std"].shape == (8, 8) and tables["misspecification"].shape == (5, 5)
    assert float(tables["misspecification"][0, 0]) == 0.0 and float(tables["misspecification"].max()) > 0
    std_rows, mis_rows = table_rows(tables)
    reference = list(csv.DictReader(open("docs/results/original_policy_std.csv")))
    assert [(r["believed_b"], r["believed_k"]) for r in std_rows] == [
        (float(r["believed_b"]), float(r["believed_k"])) for r in reference
    ]
    assert len(mis_rows) == 25 and all(r["policy_std"] >= policy.min_std for r in std_rows)
    cmp = compare_std(std_rows, reference)
    assert 0 < cmp["mean_abs_diff"] <= cmp["max_abs_diff"] and len(cmp["by_b"]) == 8
    bad = tmp_path / "bad.csv"
    bad.write_text("b,k\n1,2\n")
    assert main(["teacher", "tables", "--out", str(tmp_path / "t"), "--reference", str(bad)]) == 2
    assert "believed_b" in capsys.readouterr().err and not (tmp_path / "t").exists()
