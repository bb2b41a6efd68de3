# One grasp on one unknown item on a table, in PyBullet: noisy SR305 depth -> inpainting ->
# pix2stiffness (the shipped checkpoint) -> FGE's 10 best grasps re-ranked by the estimated mean
# of stiffness -> execute at 62.5 N. `scorer: {type: stiffness_fge}` alone is the paper's eq 8.
#   gentlegrasp run configs/pipeline.yaml --out out/run
backend:   {type: pybullet}
sensor:    {type: sr305, width: 256, height: 256, seed: 0}
estimator: {type: pix2stiffness}
scorer:    {type: stiffness_fge, single_score: graspability, rerank: mean_stiffness, rerank_pool: 10}
scene:     {mode: table, split: unknown, items: [snack_box], seed: 0}
execute:   {enabled: true, force: 62.5}
output:    {images: true, top_k: 5}
