# A third of the user-adaptation grid, to check a user model against Fig. 3 and Fig. 8 before the
# whole grid: b, k in {0, .5, 1}, alpha = 1, 4 seeds, LIFT and copy-the-teacher, 72 cells of the
# paper's schedule (5 sessions x 2,000 samples, 2,000 Adam steps after each), `preset: original`.
# Pass the user model as `teacher=NAME|DIR` (docs/user_model.md); the Fig. 8 curves are its
# per-session rows.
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
    values: [0.0, 0.5, 1.0]
  noise_slope:
    values: [0.0, 0.5, 1.0]
  alpha:
    value: 1.0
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
