# Perception only, on recorded depth images (no simulator): replay every depth file of a folder,
# estimate stiffness with the shipped pix2stiffness checkpoint, rank grasps with stiffness-FGE.
# Paths are relative to the folder you run in; from the repository root:
#   gentlegrasp validate docs/examples/real_images.yaml
#   gentlegrasp run docs/examples/real_images.yaml --out out/real    # out/real/frame_000/, ...
#   gentlegrasp view out/real/frame_000
backend:   {type: none}
sensor:    {type: files, depth: tests/data/real, intrinsics: tests/data/real/intrinsics.json}
estimator: {type: pix2stiffness}
scorer:    {type: stiffness_fge, single_score: graspability, rerank: mean_stiffness, rerank_pool: 10}
execute:   {enabled: false}
output:    {images: true, top_k: 5}
