# pix2stiffness at the paper's 256 x 256 on 2 CPU cores (issue 10 item 4); see README "How the
# default checkpoint was made" and docs/pix2stiffness.md "256 x 256 on the CPU":
#   gentlegrasp train --data data/train_mixed --input depth --out runs/cpu256_mixed \
#       --config configs/train/cpu256_mixed.yaml --epochs 10 --threads 2 --seed 0
# `cpu256` preset (ngf 16, num_downs 7, 256 x 256: the `cpu` network's layers with a 2 x 2
# bottleneck), depth as height above the support over 0.3 m (as the 128 px default), batch 4;
# data: PyBullet and MuJoCo train splits in one folder (data/train_mixed).
model:
  preset: cpu256
  preprocess: {contrast_mode: height, height_range: 0.3}
batch_size: 4
