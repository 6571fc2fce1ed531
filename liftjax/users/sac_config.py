"""The teacher's SAC settings (liftjax.users.sac trains with them): plain values, no JAX.

The defaults are liftjax's; `PRESETS["original"]` sets the original code's (KilianFt/LIFT,
torchrl) value of each user-model difference: raw observations, its std mapping, bootstrapping
through truncation, one env collecting 1,000 frames before 1,000 updates (docs/user_model.md).
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class SACConfig:
    robot: str = "gripper"
    total_env_steps: int = 150_000
    n_envs: int = 64
    updates_per_step: int = 64  # gradient steps per lockstep env step (UTD 1 at 64 envs)
    random_steps: int = 5_000  # uniform-action frames before learning (the original's 5k)
    batch_size: int = 256
    learning_rate: float = 3e-4
    discount: float = 0.99
    reward_scaling: float = 1.0
    tau: float = 0.005  # the original's polyak 0.995
    replay_size: int = 1_000_000
    episode_length: int = 50
    hidden: tuple = (256, 256, 256)
    z_range: tuple = (-0.2, 1.2)
    target_entropy: float = -3.0
    min_std: float = 0.1  # added to the pre-tanh softplus std
    grad_clip: float | None = 1.0  # global norm, actor and critic; None: no clipping
    normalize_observations: bool = True  # brax's running normaliser; False: the raw observation (the original)
    std_mapping: str = "softplus"  # STD_MAPPINGS: "softplus" (brax) or "biased_softplus" (the original's)
    bootstrap_truncation: bool = False  # False: the truncated step leaves the critic loss (brax); True: torchrl's
    collect_steps: int = 1  # lockstep env steps collected before an iteration's updates (the original: 1,000)

    @property
    def updates_per_iteration(self) -> int:
        return self.updates_per_step * self.collect_steps


STD_MAPPINGS = ("softplus", "biased_softplus")
# `liftjax teacher train --preset NAME`: the values it sets (flags given beside it win).
PRESETS = {
    "liftjax": {},
    "original": {
        "normalize_observations": False,  # its MLPs read the concatenated observation as it is
        "std_mapping": "biased_softplus",  # NormalParamExtractor("biased_softplus_1.0", scale_lb=0.1)
        "bootstrap_truncation": True,  # torchrl's TD(0) target stops only at `terminated`
        "n_envs": 1,  # env_per_collector
        "collect_steps": 1000,  # frames_per_batch, then frames_per_batch x utd_ratio updates
        "updates_per_step": 1,  # utd_ratio 1
    },
}
