# `gentlegrasp demo` defaults: the paper's §4.2 evaluation (Table 2, Figure 6) on the unknown
# items, one item on a table per scene: noisy SR305 depth -> inpainting -> pix2stiffness ->
# grasps. As in §4.2 the contact/collision images come from the segmentation image.
backend: {type: pybullet}
sensor: {type: sr305, width: 256, height: 256}
estimator: {type: pix2stiffness}
# Scorer presets (shared with `gentlegrasp evaluate grasps`; options given here override them):
# ours = `rerank`: FGE proposes its 10 best distinct grasps, the estimated mean of stiffness
# picks one (stiffness_fge, single_score: graspability, rerank: mean_stiffness, rerank_pool: 10).
scorer: {type: rerank, contact_source: segmentation}
compare:
  fge: {type: fge, contact_source: segmentation}                  # the baseline, FGE [17]
  paper: {type: eq8, contact_source: segmentation}                # eqs 6-10 exactly (G_st)
scene: {mode: table, split: unknown, seed: 0}
execute: {enabled: true, force: 62.5}
