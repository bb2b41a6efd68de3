# Bin picking in MuJoCo (paper §5.2): five unknown items dropped into the bin, clutter-mode
# height search (10 mm steps, 6 heights), candidates re-scored by the mean of stiffness.
#   gentlegrasp run configs/clutter_mujoco.yaml --out out/clutter
backend:   {type: mujoco}
sensor:    {type: sr305, width: 256, height: 256, seed: 0}
estimator: {type: pix2stiffness}
scorer:    {type: stiffness_fge, mode: clutter}
scene:     {mode: bin, split: unknown, num_items: 5, seed: 0}
execute:   {enabled: true, force: 62.5}
