# LIFT's gain across people: the paper's user-adaptation settings (the original code's, as
# sweeps/user_adaptation.yaml) at believed noise b in {0, 1} (k = 0, alpha = 1) for every
# evaluation person of the Myo Armband Dataset (18), 4 seeds, LIFT and copy-the-teacher: 288 cells
# of 5 sessions x 2,000 samples, 2,000 Adam steps after each session. `split: shared` pre-trains
# once on the pre-training people (the last 3 of them validate), so no evaluation person
# pre-trains or selects the decoder, and the target person is a traced axis: one compiled
# program per method. Needs `data` (the real dataset or its export): data=PATH.
# `preset: original` names people by name and validates on eval/Male8 and pretrain/Female4 (the
# original's, for its one target); here each sub-dataset's person is one (`people: recordings`) and
# the shared split's own validation people hold (`validation: null`), so all 18 evaluation people
# are targets and the 19 training people's 27,623 rows reach 2,000 steps a session.
program: scripts/train_mi_iter.py
method: grid
metric:
  name: encoder_mae
  goal: minimize
parameters:
  preset:
    value: original
  split:
    value: shared
  people:
    value: recordings
  validation:
    value: null
  target:
    value: all
  seed:
    values: [1001, 123, 10, 56324]
  noise:
    values: [0.0, 1.0]
  noise_slope:
    value: 0.0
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
