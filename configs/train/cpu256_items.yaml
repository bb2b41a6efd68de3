# pix2stiffness at 256 x 256, fine-tuned from the 128 px model with the L1 of item pixels counted
# 4 times (issue 10 item 4; docs/pix2stiffness.md "Item-weighted L1"):
#   gentlegrasp train --data data/train_mixed --input depth --out runs/cpu256_items \
#       --config configs/train/cpu256_items.yaml --epochs 4 --threads 2 --seed 0
# configs/train/cpu256_finetune.yaml plus l1_item_weight 4, the train set's background / item
# pixel ratio (4.15 on data/train_mixed): item and background pixels then weigh the same in the
# L1 sum. On both backends' 200-scene unknown splits it lowered the item-pixel RMSE by 3.7-3.8
# (paired 95 % intervals -4.7..-3.0) and the whole-image RMSE by 0.4; weight 10 lowered the item
# RMSE a little more but raised the whole-image RMSE (speckle on the background).
model:
  preset: cpu256
  preprocess: {contrast_mode: height, height_range: 0.3}
batch_size: 4
lr: 1.0e-4
l1_item_weight: 4
init_generator: runs/depth_height
