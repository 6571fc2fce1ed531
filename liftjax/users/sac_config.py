"""The teacher's SAC settings (liftjax.users.sac trains with them): plain values, no JAX."""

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

    @property
    def iterations(self) -> int:
        return max(1, self.total_env_steps // self.n_envs)
