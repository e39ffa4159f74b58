# The shipped detector checkpoint (lopf/data/detector.pt) is made with this file:
#   python -m training.build --config configs/train/default.yaml   # the cluster dataset (about 3 minutes)
#   python -m training.train --config configs/train/default.yaml   # training and the held-out test
# Any key left out keeps its default (training/config.py).
dataset:
  out: training/data/clusters.npz
  scenarios: [all]            # every scenario of the suite: indoor, outdoor, crowds, standing, pairs
  seeds: [0, 1, 2, 3, 4, 5]   # evaluation uses other seeds
  frames: 40                  # frames per scenario and seed ...
  every: 10                   # ... one in every 10
  sensors: {vlp16: 0.6, vlp32c: 0.1, hdl32e: 0.1, hdl64e: 0.1, os1-64: 0.1}
  decimate: 0.7               # denser sensors: this share of frames thinned to a VLP-16's 16 beams
  mount_height_m: [0.6, 1.2]
  copies: 1                   # augmented copies of every cluster (turned, thinned, farther, jittered)
  piece_ratio: 0.0            # a cluster with under this share of the points of its person's largest cluster is not a person (0: every cluster is; the shipped checkpoint)
  workers: 2
  lopf: {}                    # lopf settings of the detector front end that cuts the clusters, as in configs/default.yaml ({}: its defaults)
  recordings: []              # your own: [{source: path/to/recording, labels: path/to/labels}]
train:
  grid: [8, 8, 4]
  epochs: 1000                # the paper's; early stopping ends far sooner
  patience: 12
  batch: 256
  augment: 0.0                # the shipped checkpoint: the stored copies only (0.5: fresh copies every epoch)
  lr: 0.001
  betas: [0.9, 0.99]
  eps: 1.0e-8
  test_fraction: 0.1
  val_fraction: 0.1
  threads: 2
  out: lopf/data/detector.pt
  report: training/results/train.md
