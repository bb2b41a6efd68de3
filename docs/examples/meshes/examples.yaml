# Three mesh items made for the docs and tests (docs/catalog.md; meshes from make_meshes.py).
# Use them with: GENTLEGRASP_ITEMS=docs/examples/meshes/examples.yaml gentlegrasp items
format: gentlegrasp.items/1
items:
  - name: soft_ball
    title: "foam ball with a hard valve"
    category: other
    split: unknown
    density: 60                       # kg/m^3: foam
    appearance: {body: 'ffb300'}
    geometry: {type: mesh, file: soft_ball.stl, units: mm}
    hardness:
      default: 12                     # Shore-like reading of the foam
      vertex_map: soft_ball_paint.txt # painted: the valve patch on top reads 80
  - name: peanut_toy
    title: "peanut squeeze toy"
    category: other
    split: unknown
    mass: 0.08
    appearance: {body: 'a1887f', groups: {waist: '6d4c41'}}
    geometry: {type: mesh, file: peanut.glb, up: y, decomposition: coacd}
    hardness:
      default: 40
      regions:
        - {group: waist, hardness: 18}          # the soft squeezable middle
        - {band: [0.0, 0.008], hardness: 70}    # the moulded end caps
        - {band: [0.116, 0.124], hardness: 70}
  - name: foam_l_block
    title: "L-shaped foam block"
    category: other
    split: unknown
    mass: 0.03
    appearance: {body: '4fc3f7'}
    geometry: {type: mesh, file: l_block.obj, units: cm}
    hardness:
      default: 22
      regions:
        - {facing: [0, 0, 1], max_angle: 30, hardness: 35}   # the skin on the top face
