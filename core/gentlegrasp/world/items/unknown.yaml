# Unknown items (the validation shapes of paper Figure 6 / Table 2).
# Format: docs/catalog.md. Hardness values are Shore-like durometer readings (0-100).
format: gentlegrasp.items/1
items:
  - name: flask_bottle
    title: "Bottle 1: long-neck flask"
    category: bottle
    split: unknown
    mass: 0.6
    appearance: {body: 'd7ccc8', label: '5d4037', label_band: [0.03, 0.08], cap: '3e2723'}
    geometry:
      type: bottle
      radius: 0.038
      body_height: 0.11
      shoulder_height: 0.06
      neck_radius: 0.013
      neck_height: 0.04
      cap_radius: 0.014
      cap_height: 0.018
    hardness:
      wall: 30
      bottom: 76
      shoulder: 62
  - name: lotion_bottle
    title: "Bottle 2: flat lotion bottle"
    category: bottle
    split: unknown
    mass: 0.4
    appearance: {body: 'e1bee7', label: '00897b', label_band: [0.04, 0.1], cap: 'fafafa'}
    geometry:
      type: bottle
      radius: 0.04
      body_height: 0.14
      shoulder_height: 0.015
      neck_radius: 0.012
      neck_height: 0.01
      cap_radius: 0.018
      cap_height: 0.04
      oval: 0.5
    hardness:
      wall: 32
      flat_soft: 16
      bottom: 68
      shoulder: 60
  - name: vitamin_bottle
    title: "Bottle 3: hard vitamin jar"
    category: bottle
    split: unknown
    mass: 0.25
    appearance: {body: 'fff3e0', label: 'bf360c', label_band: [0.02, 0.06], cap: 'ffffff'}
    geometry:
      type: bottle
      radius: 0.03
      body_height: 0.08
      shoulder_height: 0.015
      neck_radius: 0.024
      neck_height: 0.006
      cap_radius: 0.028
      cap_height: 0.02
    hardness:
      wall: 70
      bottom: 86
      shoulder: 80
      neck: 90
      falloff: 0.01
  - name: big_water_bottle
    title: "Bottle 4: 2 l water bottle"
    category: bottle
    split: unknown
    mass: 1.4
    appearance: {body: 'e3f2fd', label: '0277bd', label_band: [0.1, 0.18], cap: '0277bd'}
    geometry:
      type: bottle
      radius: 0.05
      body_height: 0.24
      shoulder_height: 0.06
      neck_radius: 0.0135
      neck_height: 0.02
      cap_radius: 0.015
      cap_height: 0.02
    hardness:
      wall: 20
      bottom: 78
      shoulder: 56
      ribs:
        - {z: 0.04, half_width: 0.004, hardness: 44}
        - {z: 0.07, half_width: 0.004, hardness: 44}
        - {z: 0.2, half_width: 0.004, hardness: 44}
        - {z: 0.225, half_width: 0.004, hardness: 44}
  - name: gift_box
    title: "Box 1: gift box"
    category: box
    split: unknown
    mass: 0.2
    appearance: {body: 'f48fb1', label: 'fce4ec', label_band: [0.035, 0.05]}
    geometry:
      type: box
      size: [0.15, 0.1, 0.08]
      bevel: 0.005
    hardness:
      face: 28
      top: 34
      edge: 80
      corner: 92
  - name: snack_box
    title: "Box 2: snack box"
    category: box
    split: unknown
    mass: 0.1
    appearance: {body: 'ffb74d', label: '3949ab', label_band: [0.012, 0.03]}
    geometry:
      type: box
      size: [0.17, 0.09, 0.042]
      bevel: 0.0015
    hardness:
      face: 22
      top: 26
      edge: 70
      corner: 88
  - name: soap_box
    title: "Box 3: soap box"
    category: box
    split: unknown
    mass: 0.13
    appearance: {body: '80cbc4', label: 'ffffff', label_band: [0.012, 0.03]}
    geometry:
      type: box
      size: [0.095, 0.065, 0.042]
    hardness:
      face: 52
      top: 55
      edge: 86
      corner: 95
