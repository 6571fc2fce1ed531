"""Meta-RL SAC for the conditioned user policy, from brax's SAC networks, losses and replay buffer.

`make_train(config)` returns a pure `train(key, variant=None) -> (TrainState, metrics)` (jit-able
and vmap-able whole): n_envs user-noise envs (beliefs z drawn per episode from z_range^2) step in
lockstep; an iteration collects `collect_steps` lockstep steps (collect_steps x n_envs
transitions) and then runs collect_steps x `updates_per_step` gradient steps of batch 256, so the
update-to-data ratio is updates_per_step / n_envs. Episodes end by truncation and reset with a
fresh key (new goal and belief); the stored next observation is the episode's own last one, so
the truncated step can be bootstrapped (`bootstrap_truncation`) or left out of the critic loss
(brax's). `Variant` holds the settings that are traced (one program vmapped over variants).

Paper settings: 3 x 256 ReLU for policy and critic, lr 3e-4, batch 256, discount 0.99, automatic
temperature from 1.0. The original's SAC (torchrl) settings, the defaults here: target entropy -3
(-|A|; brax's own is -1.5), the temperature loss -log_alpha * (log_prob + target_entropy) (brax's
multiplies by alpha instead), minimum std 0.1, gradient norm clipped at 1.0 (actor and critic),
episode length 50. The user-model differences from the original (observation normaliser, std
mapping, truncation, collection) are SACConfig keys whose original values PRESETS["original"] sets.
"""

from __future__ import annotations

from liftjax.envs import _mjx  # noqa: F401  (first: brax imports MJX, quietly here)

# isort: split

import dataclasses

import jax
import jax.numpy as jnp
import optax
from brax.training import replay_buffers
from brax.training.acme import running_statistics, specs
from brax.training.agents.sac import losses as sac_losses
from brax.training.types import Transition
from flax import struct

from liftjax import envs
from liftjax.users.policy import PolicyParams, make_networks
from liftjax.users.sac_config import SACConfig


@struct.dataclass
class Variant:
    """The SAC settings that are traced (0/1 floats, any leading shape under vmap): whether the
    running observation normaliser is updated (0: it stays at mean 0, std 1, so the networks read
    the raw observation) and whether the truncated step is bootstrapped."""

    normalize_observations: jax.Array
    bootstrap_truncation: jax.Array

    @classmethod
    def of(cls, cfg: SACConfig) -> "Variant":
        return cls(jnp.float32(cfg.normalize_observations), jnp.float32(cfg.bootstrap_truncation))


TRACED = tuple(f.name for f in dataclasses.fields(Variant))


@struct.dataclass
class TrainState:
    policy_params: dict
    q_params: dict
    target_q_params: dict
    log_alpha: jax.Array
    policy_opt: optax.OptState
    q_opt: optax.OptState
    alpha_opt: optax.OptState
    normalizer: running_statistics.RunningStatisticsState

    def policy(self) -> PolicyParams:
        return PolicyParams(self.normalizer, self.policy_params)


def make_env(cfg: SACConfig) -> envs.UserNoise:
    return envs.UserNoise(
        envs.make("FetchReach", robot=cfg.robot, episode_length=cfg.episode_length), z_range=cfg.z_range
    )


def make_train(cfg: SACConfig, progress=None):
    """(train(key, variant=None) -> (TrainState, per-iteration metrics), init). variant: a Variant
    (traced), None for cfg's own values. progress: None, or a host function progress(iteration,
    iterations) the compiled loop calls about 50 times (once per batch of vmapped runs)."""
    env = make_env(cfg)
    obs_size = env.observation_size
    nets = make_networks(obs_size, cfg.hidden, cfg.min_std, cfg.std_mapping)
    opt = optax.adam(cfg.learning_rate)
    clipped = optax.chain(optax.clip_by_global_norm(cfg.grad_clip), opt) if cfg.grad_clip else opt
    buffer = _replay_buffer(cfg, obs_size)
    v_reset, v_step = jax.vmap(env.reset), jax.vmap(env.step)

    init = _make_init(nets, obs_size, opt, clipped)
    sgd_step = _make_sgd_step(cfg, nets, opt, clipped)
    env_step = _make_env_step(cfg, nets, v_step, v_reset)

    def train(key, variant: Variant | None = None):
        variant = Variant.of(cfg) if variant is None else variant
        k_init, k_env, k_buf, k_loop = jax.random.split(key, 4)
        ts = init(k_init)
        env_state = v_reset(jax.random.split(k_env, cfg.n_envs))
        buf = buffer.init(k_buf)
        n_random = max(1, cfg.random_steps // cfg.n_envs)

        def prefill(carry, key):
            ts, env_state, buf = carry
            ts, env_state, tr, _ = env_step(ts, env_state, key, variant, random=True)
            return (ts, env_state, buffer.insert(buf, tr)), None

        k_pre, k_loop = jax.random.split(k_loop)
        (ts, env_state, buf), _ = jax.lax.scan(prefill, (ts, env_state, buf), jax.random.split(k_pre, n_random))

        n_iter = max(1, (cfg.total_env_steps // cfg.n_envs - n_random) // cfg.collect_steps)
        every = max(1, n_iter // 50)

        def iteration(carry, xs):
            ts, env_state, buf = carry
            key, i = xs
            if progress is not None:
                report = lambda: jax.debug.callback(progress, i + 1, n_iter)  # noqa: E731
                jax.lax.cond((i + 1) % every == 0, report, lambda: None)
            k_env, k_sgd = jax.random.split(key)

            def collect(carry, key):
                ts, env_state = carry
                ts, env_state, tr, nxt = env_step(ts, env_state, key, variant, random=False)
                return (ts, env_state), (tr, nxt.reward, nxt.info["is_success"])

            keys = jax.random.split(k_env, cfg.collect_steps)
            (ts, env_state), (tr, reward, success) = jax.lax.scan(collect, (ts, env_state), keys)
            buf = buffer.insert(buf, jax.tree_util.tree_map(lambda v: v.reshape((-1,) + v.shape[2:]), tr))

            def update(carry, key):
                ts, buf = carry
                buf, batch = buffer.sample(buf)
                ts, m = sgd_step(ts, batch, key)
                return (ts, buf), m

            (ts, buf), m = jax.lax.scan(update, (ts, buf), jax.random.split(k_sgd, cfg.updates_per_iteration))
            m = jax.tree_util.tree_map(jnp.mean, m)
            m["reward"] = reward.mean()
            m["success"] = success.mean()
            return (ts, env_state, buf), m

        xs = (jax.random.split(k_loop, n_iter), jnp.arange(n_iter))
        (ts, _, _), metrics = jax.lax.scan(iteration, (ts, env_state, buf), xs)
        return ts, metrics

    return train, init


def _make_init(nets, obs_size: int, opt, clipped):
    """`init(key) -> TrainState`: fresh networks, temperature 1.0, the optimisers' states and an
    empty observation normaliser."""

    def init(key) -> TrainState:
        kp, kq = jax.random.split(key)
        policy_params = nets.policy_network.init(kp)
        q_params = nets.q_network.init(kq)
        log_alpha = jnp.zeros(())  # temperature 1.0
        normalizer = running_statistics.init_state(specs.Array((obs_size,), jnp.float32))
        return TrainState(
            policy_params,
            q_params,
            q_params,
            log_alpha,
            clipped.init(policy_params),
            clipped.init(q_params),
            opt.init(log_alpha),
            normalizer,
        )

    return init


def _replay_buffer(cfg: SACConfig, obs_size: int):
    """brax's uniform replay queue of cfg.replay_size transitions, sampled cfg.batch_size at a time."""
    dummy = Transition(
        observation=jnp.zeros(obs_size),
        action=jnp.zeros(3),
        reward=jnp.zeros(()),
        discount=jnp.zeros(()),
        next_observation=jnp.zeros(obs_size),
        extras={"state_extras": {"truncation": jnp.zeros(())}, "policy_extras": {}},
    )
    return replay_buffers.UniformSamplingQueue(cfg.replay_size, dummy, cfg.batch_size)


def _make_sgd_step(cfg: SACConfig, nets, opt, clipped):
    """`sgd_step(ts, batch, key) -> (ts, metrics)`: one SAC update (temperature, critic, actor, the
    target critic's Polyak average), brax's critic and actor losses and the temperature's."""
    dist = nets.parametric_action_distribution
    _, critic_loss, actor_loss = sac_losses.make_losses(
        nets, reward_scaling=cfg.reward_scaling, discounting=cfg.discount, action_size=3
    )

    def alpha_loss(log_alpha, policy_params, normalizer, transitions, key):
        logits = nets.policy_network.apply(normalizer, policy_params, transitions.observation)
        log_prob = dist.log_prob(logits, dist.sample_no_postprocessing(logits, key))
        return -jnp.mean(log_alpha * jax.lax.stop_gradient(log_prob + cfg.target_entropy))

    def sgd_step(ts: TrainState, batch: Transition, key):
        ka, kc, kp = jax.random.split(key, 3)
        a_loss, g = jax.value_and_grad(alpha_loss)(ts.log_alpha, ts.policy_params, ts.normalizer, batch, ka)
        upd, alpha_opt = opt.update(g, ts.alpha_opt)
        log_alpha = optax.apply_updates(ts.log_alpha, upd)
        alpha = jnp.exp(log_alpha)
        c_loss, g = jax.value_and_grad(critic_loss)(
            ts.q_params, ts.policy_params, ts.normalizer, ts.target_q_params, alpha, batch, kc
        )
        upd, q_opt = clipped.update(g, ts.q_opt)
        q_params = optax.apply_updates(ts.q_params, upd)
        p_loss, g = jax.value_and_grad(actor_loss)(ts.policy_params, ts.normalizer, q_params, alpha, batch, kp)
        upd, policy_opt = clipped.update(g, ts.policy_opt)
        policy_params = optax.apply_updates(ts.policy_params, upd)
        target = jax.tree_util.tree_map(lambda t, q: (1 - cfg.tau) * t + cfg.tau * q, ts.target_q_params, q_params)
        ts = ts.replace(
            policy_params=policy_params,
            q_params=q_params,
            target_q_params=target,
            log_alpha=log_alpha,
            policy_opt=policy_opt,
            q_opt=q_opt,
            alpha_opt=alpha_opt,
        )
        return ts, {"alpha_loss": a_loss, "critic_loss": c_loss, "actor_loss": p_loss, "alpha": alpha}

    return sgd_step


def _make_env_step(cfg: SACConfig, nets, v_step, v_reset):
    """`env_step(ts, env_state, key, variant, random) -> (ts, next state (reset where done),
    transition, the step's state)`: one step of the cfg.n_envs envs, the policy's sampled action
    (uniform where `random`), the observation normaliser updated where the variant keeps one."""
    dist = nets.parametric_action_distribution

    def env_step(ts: TrainState, env_state, key, variant: Variant, random: bool):
        ka, kr = jax.random.split(key)
        if random:
            action = jax.random.uniform(ka, (cfg.n_envs, 3), minval=-1.0, maxval=1.0)
        else:
            logits = nets.policy_network.apply(ts.normalizer, ts.policy_params, env_state.obs)
            action = dist.sample(logits, ka)
        nxt = v_step(env_state, action)
        tr = Transition(
            observation=env_state.obs,
            action=action,
            reward=nxt.reward,
            discount=jnp.ones(cfg.n_envs),
            next_observation=nxt.obs,
            extras={
                "state_extras": {"truncation": nxt.info["truncation"] * (1.0 - variant.bootstrap_truncation)},
                "policy_extras": {},
            },
        )
        fresh = v_reset(jax.random.split(kr, cfg.n_envs))
        done = nxt.done.astype(bool)
        reset = jax.tree_util.tree_map(
            lambda f, n: jnp.where(done.reshape(done.shape + (1,) * (n.ndim - 1)), f, n), fresh, nxt
        )
        updated = running_statistics.update(ts.normalizer, env_state.obs)
        keep = variant.normalize_observations > 0
        ts = ts.replace(normalizer=jax.tree_util.tree_map(lambda u, o: jnp.where(keep, u, o), updated, ts.normalizer))
        return ts, reset, tr, nxt

    return env_step
