# Training items (seen while training pix2stiffness).
# Format: docs/catalog.md. Hardness values are Shore-like durometer readings (0-100).
format: gentlegrasp.items/1
items:
  - name: water_bottle
    title: "500 ml water bottle"
    category: bottle
    split: train
    mass: 0.52
    appearance: {body: 'b9d9ec', label: '1f6fb2', label_band: [0.05, 0.1], cap: '2a5bd7'}
    geometry:
      type: bottle
      radius: 0.033
      body_height: 0.13
      shoulder_height: 0.045
      neck_radius: 0.0135
      neck_height: 0.015
      cap_radius: 0.015
      cap_height: 0.02
    hardness:
      wall: 18
      bottom: 70
      shoulder: 55
      ribs:
        - {z: 0.035, half_width: 0.004, hardness: 45}
        - {z: 0.115, half_width: 0.004, hardness: 45}
  - name: soda_bottle
    title: "1.5 l soda bottle"
    category: bottle
    split: train
    mass: 1.2
    appearance: {body: 'c8e6c9', label: 'c62828', label_band: [0.08, 0.16], cap: 'b71c1c'}
    geometry:
      type: bottle
      radius: 0.045
      body_height: 0.22
      shoulder_height: 0.06
      neck_radius: 0.0135
      neck_height: 0.02
      cap_radius: 0.015
      cap_height: 0.022
    hardness:
      wall: 30
      bottom: 82
      shoulder: 62
      neck: 88
  - name: shampoo_bottle
    title: "oval shampoo bottle"
    category: bottle
    split: train
    mass: 0.35
    appearance: {body: 'f8bbd0', label: '6a1b9a', label_band: [0.03, 0.11], cap: 'ffffff'}
    geometry:
      type: bottle
      radius: 0.035
      body_height: 0.15
      shoulder_height: 0.02
      neck_radius: 0.012
      neck_height: 0.012
      cap_radius: 0.016
      cap_height: 0.03
      oval: 0.6
    hardness:
      wall: 38
      flat_soft: 16
      bottom: 70
      shoulder: 62
      neck: 82
      cap: 92
  - name: detergent_bottle
    title: "flat-oval detergent bottle"
    category: bottle
    split: train
    mass: 0.9
    appearance: {body: 'ffe082', label: '0d47a1', label_band: [0.04, 0.13], cap: '1565c0'}
    geometry:
      type: bottle
      radius: 0.05
      body_height: 0.18
      shoulder_height: 0.04
      neck_radius: 0.017
      neck_height: 0.015
      cap_radius: 0.022
      cap_height: 0.035
      oval: 0.7
    hardness:
      wall: 46
      flat_soft: 12
      bottom: 76
      shoulder: 66
  - name: juice_bottle
    title: "1 l juice bottle"
    category: bottle
    split: train
    mass: 1.0
    appearance: {body: 'ffcc80', label: '2e7d32', label_band: [0.06, 0.12], cap: '2e7d32'}
    geometry:
      type: bottle
      radius: 0.04
      body_height: 0.17
      shoulder_height: 0.05
      neck_radius: 0.017
      neck_height: 0.02
      cap_radius: 0.019
      cap_height: 0.02
    hardness:
      wall: 27
      bottom: 76
      shoulder: 60
      ribs:
        - {z: 0.05, half_width: 0.005, hardness: 52}
        - {z: 0.13, half_width: 0.005, hardness: 52}
  - name: milk_jug
    title: "HDPE milk bottle"
    category: bottle
    split: train
    mass: 0.8
    appearance: {body: 'fafafa', label: '1e88e5', label_band: [0.05, 0.11], cap: '43a047'}
    geometry:
      type: bottle
      radius: 0.042
      body_height: 0.14
      shoulder_height: 0.035
      neck_radius: 0.018
      neck_height: 0.025
      cap_radius: 0.02
      cap_height: 0.02
    hardness:
      wall: 40
      bottom: 76
      shoulder: 63
      cap: 90
  - name: sauce_bottle
    title: "squeeze sauce bottle"
    category: bottle
    split: train
    mass: 0.35
    appearance: {body: 'e53935', label: 'fff59d', label_band: [0.03, 0.09], cap: 'fbc02d'}
    geometry:
      type: bottle
      radius: 0.028
      body_height: 0.12
      shoulder_height: 0.03
      neck_radius: 0.012
      neck_height: 0.01
      cap_radius: 0.02
      cap_height: 0.035
    hardness:
      wall: 12
      bottom: 60
      shoulder: 45
      neck: 72
      cap: 90
  - name: sports_bottle
    title: "sports drink bottle"
    category: bottle
    split: train
    mass: 0.6
    appearance: {body: '80deea', label: 'ff6f00', label_band: [0.09, 0.14], cap: 'ff6f00'}
    geometry:
      type: bottle
      radius: 0.036
      body_height: 0.15
      shoulder_height: 0.035
      neck_radius: 0.016
      neck_height: 0.02
      cap_radius: 0.018
      cap_height: 0.025
    hardness:
      wall: 24
      bottom: 72
      shoulder: 58
      ribs:
        - {z: 0.05, half_width: 0.004, hardness: 56}
        - {z: 0.065, half_width: 0.004, hardness: 56}
        - {z: 0.08, half_width: 0.004, hardness: 56}
  - name: tissue_box
    title: "tissue box"
    category: box
    split: train
    mass: 0.15
    appearance: {body: '90caf9', label: 'ffffff', label_band: [0.03, 0.06]}
    geometry:
      type: box
      size: [0.235, 0.118, 0.085]
      bevel: 0.003
    hardness:
      face: 18
      top: 24
      edge: 74
      corner: 90
  - name: tea_box
    title: "tea box"
    category: box
    split: train
    mass: 0.1
    appearance: {body: 'a5d6a7', label: '33691e', label_band: [0.02, 0.045]}
    geometry:
      type: box
      size: [0.125, 0.075, 0.065]
    hardness:
      face: 40
      top: 46
      edge: 80
      corner: 93
  - name: cracker_box
    title: "cracker box"
    category: box
    split: train
    mass: 0.25
    appearance: {body: 'ef9a9a', label: 'ffeb3b', label_band: [0.015, 0.04]}
    geometry:
      type: box
      size: [0.21, 0.115, 0.055]
    hardness:
      face: 24
      top: 30
      edge: 70
      corner: 86
  - name: pasta_box
    title: "pasta box"
    category: box
    split: train
    mass: 0.5
    appearance: {body: '1565c0', label: 'ffffff', label_band: [0.012, 0.033]}
    geometry:
      type: box
      size: [0.195, 0.08, 0.045]
    hardness:
      face: 34
      top: 38
      edge: 76
      corner: 90
  - name: toothpaste_box
    title: "toothpaste box"
    category: box
    split: train
    mass: 0.12
    appearance: {body: 'ffffff', label: 'd32f2f', label_band: [0.01, 0.035]}
    geometry:
      type: box
      size: [0.19, 0.045, 0.045]
      bevel: 0.0015
    hardness:
      face: 45
      top: 48
      edge: 82
      corner: 92
  - name: cookie_tin
    title: "cookie tin"
    category: box
    split: train
    mass: 0.4
    appearance: {body: 'b0bec5', label: '4e342e', label_band: [0.02, 0.04]}
    geometry:
      type: box
      size: [0.16, 0.11, 0.06]
      bevel: 0.01
    hardness:
      face: 74
      top: 76
      edge: 92
      corner: 97
      falloff: 0.015
  - name: juice_carton
    title: "1 l juice carton"
    category: box
    split: train
    mass: 1.0
    appearance: {body: 'fff9c4', label: 'f57f17', label_band: [0.06, 0.14]}
    geometry:
      type: box
      size: [0.07, 0.07, 0.19]
      bevel: 0.004
    hardness:
      face: 28
      top: 66
      edge: 80
      corner: 92
