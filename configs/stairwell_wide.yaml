# A second confined space for transfer tests (benchmarks/transfer.py): a longer, taller
# switchback stairwell with a narrow (1 m) open well. Same schema as configs/staircase.yaml.
#
# ONLY name, grid and scene differ from configs/staircase.yaml: both take their physics
# from the defaults of envs.config. tests/test_transfer.py checks that the resolved physics
# sections are equal.
name: stairwell_wide

# 18 x 14 x 32 cells.
grid:
  resolution: 0.25
  origin: [0.0, 0.0, 0.0]
  size: [4.5, 3.5, 8.0]
  connectivity: 26

# Four 1.25 m wide flights of 7 steps (rise 0.25 m, run 0.357 m), alternating sides of a
# 1 m wide open well (x 1..3.5, y 1.25..2.25) with railings on both sides: level 1 floor
# (z = 0), mid landing m1 (z = 1.75, x 3.5..4.5) where the ground robot stands, level 2
# landing (z = 3.5, x 0..1), mid landing m2 (z = 5.25, x 3.5..4.5) and a top landing on
# one side only (z = 7.0, x 0..1, y 2.25..3.5). Ceiling at z = 8.
scene:
  boxes:       # axis-aligned boxes [min, max]; kind: wall | railing
    - {name: floor,      kind: wall, min: [-0.1, -0.1, -0.1], max: [4.6, 3.6, 0.0]}
    - {name: ceiling,    kind: wall, min: [-0.1, -0.1, 8.0],  max: [4.6, 3.6, 8.1]}
    - {name: wall_x0,    kind: wall, min: [-0.1, -0.1, 0.0],  max: [0.0, 3.6, 8.0]}
    - {name: wall_x1,    kind: wall, min: [4.5, -0.1, 0.0],   max: [4.6, 3.6, 8.0]}
    - {name: wall_y0,    kind: wall, min: [0.0, -0.1, 0.0],   max: [4.5, 0.0, 8.0]}
    - {name: wall_y1,    kind: wall, min: [0.0, 3.5, 0.0],    max: [4.5, 3.6, 8.0]}
    - {name: landing_m1, kind: wall, min: [3.5, 0.0, 1.55],   max: [4.5, 3.5, 1.75]}
    - {name: landing_l2, kind: wall, min: [0.0, 0.0, 3.3],    max: [1.0, 3.5, 3.5]}
    - {name: landing_m2, kind: wall, min: [3.5, 0.0, 5.05],   max: [4.5, 3.5, 5.25]}
    - {name: landing_l3, kind: wall, min: [0.0, 2.25, 6.8],   max: [1.0, 3.5, 7.0]}
  flights:     # stair flights: steps from (x_from, z_from) to (x_to, z_to), slab under steps
    - {name: flight_a, x: [1.0, 3.5], y: [0.0, 1.25], z: [0.0, 1.75],  steps: 7, solid: true}
    - {name: flight_b, x: [3.5, 1.0], y: [2.25, 3.5], z: [1.75, 3.5],  steps: 7, solid: false}
    - {name: flight_c, x: [1.0, 3.5], y: [0.0, 1.25], z: [3.5, 5.25],  steps: 7, solid: false}
    - {name: flight_d, x: [3.5, 1.0], y: [2.25, 3.5], z: [5.25, 7.0],  steps: 7, solid: false}
  railings:    # posts + top and mid rails along a line; base height may rise (stair flights)
    - {name: rail_a,  start: [1.0, 1.25, 0.0],  end: [3.5, 1.25, 1.75]}
    - {name: rail_b,  start: [3.5, 2.25, 1.75], end: [1.0, 2.25, 3.5]}
    - {name: rail_c,  start: [1.0, 1.25, 3.5],  end: [3.5, 1.25, 5.25]}
    - {name: rail_d,  start: [3.5, 2.25, 5.25], end: [1.0, 2.25, 7.0]}
    - {name: rail_m1, start: [3.5, 1.25, 1.75], end: [3.5, 2.25, 1.75]}
    - {name: rail_l2, start: [1.0, 1.25, 3.5],  end: [1.0, 2.25, 3.5]}
    - {name: rail_m2, start: [3.5, 1.25, 5.25], end: [3.5, 2.25, 5.25]}
    - {name: rail_l3, start: [0.0, 2.25, 7.0],  end: [1.0, 2.25, 7.0]}
  railing:
    height: 0.9
    post_size: 0.04
    rail_size: 0.04
    post_spacing: 0.5
    mid_rail: 0.45
  slab_thickness: 0.2
  # Ground robot on mid landing m1 (not on a level landing as in staircase.yaml), beside the
  # well: tether spool exit on its mast, ~1 m above the body, and the localising camera on a
  # boom reaching over the landing edge into the well, 2.375 m above the landing.
  robot:
    min: [3.65, 1.45, 1.75]
    max: [4.1, 2.05, 2.15]
    anchor: [3.875, 1.625, 3.125]
    camera: [3.625, 1.625, 4.125]
  poi: [2.25, 2.9, 1.0]          # sensor insertion point: level 1, under flight B
  viewpoints:                    # two good viewpoints (world, m); snapped to cells
    under: [1.625, 2.875, 1.125] # level 1 under flight B's slab, out of the camera's view
    well: [1.875, 1.625, 2.125]  # the open middle of the 1 m well, in view
  start: [3.875, 1.875, 3.375]   # UAV initial position (above the robot)
  goal: well                     # default goal: a viewpoint name or [x, y, z]

# Physics (sim, uav, controller, tether, disturbances, failure): the defaults of
# envs.config, each with its units and reasoning in its docstring and gathered in
# docs/simulator.md. A scene file may override any of them; this one does not.
