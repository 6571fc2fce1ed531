# The user-adaptation grid with the paper text's user model (appendix A.1): the user samples its
# intended action from pi(a | s, z) with its std scaled by rho(s), which rises from 1 at the goal
# to alpha at 0.15 m or more, so expertise alpha acts. Everything else as
# sweeps/user_adaptation.yaml (the original code's experiment, where the intent is the policy's
# mode and alpha changes nothing): 400 cells, 5 sessions x 2,000 samples, 2,000 steps each.
program: scripts/train_mi_iter.py
method: grid
metric:
  name: encoder_mae
  goal: minimize
parameters:
  preset:
    value: original
  sample_intent:
    value: true
  alpha_apply_range:
    value: [0.0, 0.15]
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
      only_copy_teacher:
        values: [false, true]
