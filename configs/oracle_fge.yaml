# Baselines: plain FGE (stiffness-blind); swap `scorer` for stiffness_fge with the oracle
# `ground_truth` estimator to see the best the stiffness map can do.
backend:   {type: pybullet}
sensor:    {type: sr305, width: 256, height: 256}
estimator: {type: ground_truth}
scorer:    {type: fge}
scene:     {mode: table, split: unknown, items: [flask_bottle], seed: 0}
execute:   {enabled: true, force: 62.5}
