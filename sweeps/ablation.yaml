# What each of the original code's choices moves (docs/results.md): the user-adaptation
# settings on a subset (b in {0, 1}, k = 0, alpha = 1, 4 seeds, both methods), once with all of
# the original's values (`preset: original`) and once with each one put back to liftjax's
# former value; the last variant is liftjax's former experiment whole. 7 variants x 16 cells.
method: grid
parameters:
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
      only_copy_teacher:
        values: [false, true]
variants:
  original: {preset: original}
  schedule_epochs: {preset: original, schedule: epochs}
  intent_sampled: {preset: original, sample_intent: true}
  episode_100: {preset: original, episode_length: 100}
  pretrain_weights_1_1_1: {preset: original, pretrain_kl_weight: 1.0}
  copy_entropy_fixed: {preset: original, copy_teacher_entropy: fixed}
  liftjax_former: {preset: liftjax, schedule: epochs}
