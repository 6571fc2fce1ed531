# The paper's user-adaptation grid (Fig. 3, 6, 7, 8) as the original code ran it: believed noise
# b x slope k in {0, .25, .5, .75, 1}^2, expertise alpha in {1, 3}, 4 seeds, LIFT and
# copy-the-teacher: 400 cells of 5 sessions x 2,000 samples, 2,000 Adam steps after each session.
# `preset: original` takes the original code's values (intents from the policy's mode, so alpha
# changes nothing; 50-step episodes; pre-training weights (1, 0.1, 1); ...: docs/sweeps.md).
# sweeps/user_adaptation_sampled.yaml runs the paper text's user model instead.
program: scripts/train_mi_iter.py
method: grid
metric:
  name: encoder_mae
  goal: minimize
parameters:
  preset:
    value: original
  seed:
    values: [1001, 123, 10, 56324]
  noise:
    values: [0.0, 0.25, 0.5, 0.75, 1.0]
  noise_slope:
    values: [0.0, 0.25, 0.5, 0.75, 1.0]
  alpha:
    values: [1.0, 3.0]
  mi:
    parameters:
      epochs:
        value: 20
      max_steps:
        value: 2000
      num_sessions:
        value: 5
      n_steps_rollout:
        value: 2000
      beta_2:
        value: 0.5
      pt_weight:
        value: 0.5
      kl_approx_method:
        value: logp
      only_copy_teacher:
        values: [false, true]
