# `gentlegrasp demo` defaults: the paper's §4.2 evaluation (Table 2, Figure 6) on the unknown
# items, one item on a table per scene, noisy SR305 depth -> inpainting -> pix2stiffness.
backend: {type: pybullet}
sensor: {type: sr305, width: 256, height: 256}
estimator: {type: pix2stiffness}
scorer: {type: stiffness_fge, contact_source: segmentation}
baseline: {type: fge, contact_source: segmentation}
scene: {mode: table, split: unknown, seed: 0}
execute: {enabled: true, force: 62.5}
output: {images: true, top_k: 3}
