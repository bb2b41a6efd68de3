# pix2stiffness at the paper's 256 x 256 on 2 CPU cores, fine-tuned from the 128 px model
# (issue 10 item 4); the commands are in README "How the default checkpoint was made":
#   gentlegrasp train --data data/train_mixed --input depth --out runs/cpu256_finetune \
#       --config configs/train/cpu256_finetune.yaml --epochs 4 --threads 2 --seed 0
# `cpu256` preset (the `cpu` network at 256 x 256, 2 x 2 bottleneck), depth as height above the
# support over 0.3 m, batch 4, half the usual learning rate, the generator starting from the
# 128 px run runs/depth_height (configs/train/depth_height.yaml; the shipped 128 px default has
# sha256 c0acfb8d...); data: PyBullet and MuJoCo train splits in one folder.
model:
  preset: cpu256
  preprocess: {contrast_mode: height, height_range: 0.3}
batch_size: 4
lr: 1.0e-4
init_generator: runs/depth_height
