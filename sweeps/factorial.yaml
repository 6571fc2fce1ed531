# Which of the original code's differences closes the gap to the paper's Fig. 3 (docs/results.md):
# the original's model (`preset: original`), then each of three of its parts put back to liftjax's
# value one at a time: the teacher (trained with the original's SAC settings, or brax's: the
# `teacher` key; `original_e100`, the teacher its first 3 variants ran with, docs/results.md),
# the decoder's dropout (0.1 after each hidden layer, acting in the rollouts too, or none) and
# who the target is (the target's recordings in both sub-datasets by its name, or the
# evaluation set's person alone: the `people` key). 4 variants of b, k in {0, .5, 1}, alpha = 1,
# 4 seeds, both methods: 288 cells at the paper's workload (5 x 2,000 steps a cell), 8 programs
# (each variant's keys are static). The other four corners of the 2 x 2 x 2 design are variants to
# add the same way.
method: grid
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
      only_copy_teacher:
        values: [false, true]
variants:
  original: {teacher: original_e100, dropout: 0.1, rollout_dropout: true, people: names}
  brax_teacher: {teacher: brax, dropout: 0.1, rollout_dropout: true, people: names}
  no_dropout: {teacher: original_e100, dropout: 0.0, rollout_dropout: false, people: names}
  own_recordings: {teacher: original_e100, dropout: 0.1, rollout_dropout: true, people: recordings}
