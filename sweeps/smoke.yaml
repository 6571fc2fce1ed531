# A small grid that finishes in a few minutes on a 2-core CPU (the README's main command):
# copy-the-teacher vs LIFT for a well-specified (b = 0) and a mis-specified (b = 1) user,
# with small networks and short sessions, on the synthetic EMG stand-in unless `data` is set.
method: grid
parameters:
  noise: {values: [0.0, 1.0]}
  noise_slope: {value: 0.0}
  alpha: {value: 1.0}
  seed: {values: [0]}
  hidden: {value: [64, 64]}
  pretrain_epochs: {value: 10}
  mi:
    parameters:
      only_copy_teacher: {values: [false, true]}
      beta_2: {value: 0.5}
      pt_weight: {value: 0.5}
      num_sessions: {value: 3}
      n_steps_rollout: {value: 500}
      max_steps: {value: 300}
      batch_size: {value: 64}
      num_neg_samples: {value: 20}
  episode_length: {value: 50}
