# pix2stiffness training config of the shipped default checkpoint:
#   gentlegrasp train --data data/train --input depth --out runs/depth_height \
#       --config configs/train/depth_height.yaml --epochs 24 --batch-size 4 --threads 2
# `cpu` preset (ngf 16, num_downs 7, 128 x 128); depth is emphasised as height above the support
# over 0.3 m instead of the per-image percentile stretch.
model:
  preset: cpu
  preprocess: {contrast_mode: height, height_range: 0.3}
