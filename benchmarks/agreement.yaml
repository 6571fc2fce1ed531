# The smoke grid over 16 seeds (64 cells), for benchmarks/smoke_agreement.py on a GPU: enough
# cells that the grid-mean difference between two critic paths has a usable standard error.
#   python benchmarks/smoke_agreement.py benchmarks/agreement.yaml hidden=[256,256,256] \
#       --variants xla-f32 xla-f32-again mgpu-bf16
method: grid
parameters:
  noise: {values: [0.0, 1.0]}
  noise_slope: {value: 0.0}
  alpha: {value: 1.0}
  seed: {values: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]}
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
