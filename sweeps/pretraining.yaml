# The paper's pre-training (its encoder, epochs and augmentations; lr 1e-3, dropout 0.1) beside a
# lower lr and more dropout, over 4 pre-training seeds: 16 cells, one vmapped program (results.csv
# has each cell's val_mae, encoder_mae and encoder_reward, docs/sweeps.md). Pass `data=` for the
# Myo Armband Dataset; without it, the synthetic EMG stand-in.
method: grid
mode: pretrain
parameters:
  pretrain_lr: {values: [0.0003, 0.001]}
  dropout: {values: [0.1, 0.3]}
  pretrain_seed: {values: [0, 1, 2, 3]}
