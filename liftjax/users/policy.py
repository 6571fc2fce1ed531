"""The conditioned policy pi(a | s, z): the teacher (z = 0) and simulated users (k, b, alpha).

The network is brax's SAC policy (3 x 256 ReLU, tanh-squashed Normal). Its input is the
18-d user observation: the env's 16-d observation and z = (k, b). A user's std is scaled per
dimension by rho(s), 1 at distance-to-goal d_min along that dimension and alpha at d_max or
more, linear in between (the paper's state-dependent variance scaling, eq. 6-9).

An observation dimension whose normaliser std is below `std_floor` (STD_FLOOR) never varied in training (the
gripper's finger entries, always 0 in liftjax's env): it is left out of the policy input
(normalised to 0, what training saw), so a value there that training never saw, such as
Gymnasium-Robotics' finger readings of ~1e-4, cannot be divided by a std of 1e-6 into a saturated
action.
"""

from __future__ import annotations

from liftjax.envs import _mjx  # noqa: F401  (first: brax imports MJX, quietly here)

# isort: split

import dataclasses
import math

import distrax
import jax
import jax.numpy as jnp
from brax.training import distribution
from brax.training.acme import running_statistics
from brax.training.agents.sac import networks as sac_networks
from flax import linen, struct

HIDDEN = (256, 256, 256)
MIN_STD = 0.1  # the original's TanhNormal scale_lb (brax's own default is 0.001)
ATANH_CLIP = 1.0 - 1e-6
STD_FLOOR = 1e-3  # far below any input that varies in training (docs/user_model.md)


class BiasedSoftplusTanh(distribution.NormalTanhDistribution):
    """The original's std mapping (tensordict's NormalParamExtractor("biased_softplus_1.0",
    scale_lb=min_std)): std = max(softplus(raw + inv_softplus(0.99)) + 0.01, min_std), so raw = 0
    gives 1.0 and the floor is a clamp (no gradient below it), where brax adds min_std."""

    def create_dist(self, parameters):
        loc, raw = jnp.split(parameters, 2, axis=-1)
        scale = jnp.maximum(jax.nn.softplus(raw + _BIAS) + 0.01, self._min_std)
        return distribution._NormalDistribution(loc=loc, scale=scale)


_BIAS = math.log(math.expm1(0.99))  # tensordict's inv_softplus(bias - min_val), bias 1.0, min_val 0.01
STD_MAPPING_CLASSES = {"softplus": distribution.NormalTanhDistribution, "biased_softplus": BiasedSoftplusTanh}


def make_networks(
    obs_size: int, hidden=HIDDEN, min_std: float = MIN_STD, std_mapping: str = "softplus"
) -> sac_networks.SACNetworks:
    """brax's SAC networks whose pre-tanh std is softplus(raw) + min_std ("softplus") or the
    original's max(biased softplus, min_std) ("biased_softplus", BiasedSoftplusTanh)."""
    nets = sac_networks.make_sac_networks(
        obs_size,
        3,
        preprocess_observations_fn=running_statistics.normalize,
        hidden_layer_sizes=tuple(hidden),
        activation=linen.relu,
    )
    return nets.replace(parametric_action_distribution=STD_MAPPING_CLASSES[std_mapping](3, min_std=min_std))


def checkpoint_min_std(meta: dict) -> float:
    """The minimum std a checkpoint was trained with (0.001, brax's, for checkpoints that predate the key)."""
    return float(meta.get("config", {}).get("min_std", 0.001))


def checkpoint_std_mapping(meta: dict) -> str:
    """The std mapping a checkpoint was trained with ("softplus" for checkpoints that predate the key)."""
    return str(meta.get("config", {}).get("std_mapping", "softplus"))


@struct.dataclass
class PolicyParams:
    """What the users and the teacher need: the observation normaliser and policy weights."""

    normalizer: running_statistics.RunningStatisticsState
    policy: dict


@struct.dataclass
class UserType:
    """A batch of simulated users (any leading shape): belief slope k, bias b, expertise alpha."""

    k: jax.Array
    b: jax.Array
    alpha: jax.Array


@dataclasses.dataclass(frozen=True)
class Policy:
    """Pure functions of (PolicyParams, observation) for the teacher and users.

    `obs` is the env's 16-d observation (unbatched; vmap for batches); actions are in (-1, 1)^3.
    """

    networks: sac_networks.SACNetworks  # their action distribution sets the minimum std
    d_min: float = 0.0
    d_max: float = 0.15
    std_floor: float = STD_FLOOR  # inputs whose normaliser std is below it are left out (0: none)

    @classmethod
    def from_meta(cls, meta: dict, **kwargs) -> "Policy":
        """The policy a checkpoint's meta describes (its hidden sizes, minimum std and std mapping)."""
        nets = make_networks(meta["obs_size"], meta["hidden"], checkpoint_min_std(meta), checkpoint_std_mapping(meta))
        return cls(nets, **kwargs)

    @property
    def min_std(self) -> float:
        """The minimum pre-tanh std (added to the softplus std, or its clamp): the networks' distribution's."""
        return self.networks.parametric_action_distribution._min_std

    def gaussian(self, params: PolicyParams, obs: jax.Array, z: jax.Array):
        """(loc, scale) of the pre-tanh Normal for observation (16,) and belief z (2,)."""
        norm = params.normalizer
        norm = norm.replace(
            std=jnp.where(norm.std < self.std_floor, jnp.inf, norm.std)
        )  # left out: (x - mean) / inf = 0
        logits = self.networks.policy_network.apply(norm, params.policy, jnp.concatenate([obs, z]))
        normal = self.networks.parametric_action_distribution.create_dist(logits)  # the checkpoint's std mapping
        return normal.loc, normal.scale

    def variance_scale(self, obs: jax.Array, alpha: jax.Array) -> jax.Array:
        """rho(s) (3,): 1 at d_min, alpha at d_max or more, per dimension."""
        d = jnp.abs(obs[13:16] - obs[0:3])
        t = jnp.clip((d - self.d_min) / (self.d_max - self.d_min), 0.0, 1.0)
        return 1.0 + (alpha - 1.0) * t

    def distribution(self, params, obs, z, rho=1.0) -> distrax.Distribution:
        loc, scale = self.gaussian(params, obs, z)
        base = distrax.MultivariateNormalDiag(loc, scale * rho)
        return distrax.Transformed(base, distrax.Block(distrax.Tanh(), ndims=1))

    # -- teacher: z = 0, no variance scaling ----------------------------------------------
    def teacher_mode(self, params, obs):
        return jnp.tanh(self.gaussian(params, obs, jnp.zeros(2))[0])

    def teacher_log_prob(self, params, obs, action):
        """log pi(a | s) of the teacher, for a in (-1, 1)^3 (clipped just inside)."""
        loc, scale = self.gaussian(params, obs, jnp.zeros(2))
        a = jnp.clip(action, -ATANH_CLIP, ATANH_CLIP)
        pre = jnp.arctanh(a)
        normal = distrax.MultivariateNormalDiag(loc, scale).log_prob(pre)
        return normal - jnp.sum(jnp.log1p(-jnp.square(a)), axis=-1)

    # -- users --------------------------------------------------------------------------
    def user_mode(self, params, obs, user: UserType):
        return jnp.tanh(self.gaussian(params, obs, jnp.stack([user.k, user.b]))[0])

    def user_action(self, key, params, obs, user: UserType, sample: bool = True):
        """The user's intended action (3,): a draw from pi(. | s, z) with std x rho(s), or its mode."""
        if not sample:
            return self.user_mode(params, obs, user)
        loc, scale = self.gaussian(params, obs, jnp.stack([user.k, user.b]))
        rho = self.variance_scale(obs, user.alpha)
        return jnp.tanh(loc + scale * rho * jax.random.normal(key, loc.shape))
