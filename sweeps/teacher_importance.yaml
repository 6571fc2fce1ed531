# The paper's teacher-importance grid (Fig. 2) as the original code ran it: beta x lambda x 4
# seeds = 120 cells, one session of 10,000 samples, for the default user (b = k = 0, alpha = 1).
# Its train_mi.py trains 20 epochs over the session's samples upsampled to the pre-training set
# (no max_steps reaches it: 20 x ceil(65,179 / 256) = 5,100 steps with the real data; the file's
# max_steps of 10,000 does not bind). `preset: original`: docs/sweeps.md.
program: LIFT/scripts/train_mi.py
method: grid
metric:
  name: encoder_reward
  goal: maximize
parameters:
  preset:
    value: original
  seed:
    values: [1001, 123, 10, 56324]
  mi:
    parameters:
      beta_2:
        values: [0.0, 0.1, 0.25, 0.5, 0.75, 1.0]
      pt_weight:
        values: [0.0, 0.25, 0.5, 0.75, 1.0]
      epochs:
        value: 20
      max_steps:
        value: 10_000
      num_sessions:
        value: 1
      n_steps_rollout:
        value: 10_000
