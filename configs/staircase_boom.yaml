# The training staircase (configs/staircase.yaml) with the carrier's camera boom at another
# extension: the camera 0.875 m above the level-2 landing and 0.375 m out past its edge,
# instead of 2.375 m above it. Trained on beside the staircase (configs/fit_risk.yaml,
# extra_train), never evaluated on. Why: with the boom high, every cell the camera cannot
# see lies under a slab the taut tether is bent over (150 collection paths: occluded states
# are bent 100% of the time, visibility and bend correlate -0.90), so the data cannot tell a
# line-of-sight risk from a tether-bend risk. With the boom low, the camera loses the upper
# flight while the cable still reaches it straight (occluded states bent 27% of the time,
# correlation -0.17). `python studies/occlusion_bend.py configs/staircase.yaml
# configs/staircase_boom.yaml` (docs/learned-risk.md).
#
# ONLY name and scene.robot.camera differ from configs/staircase.yaml: the physics are the
# defaults of envs.config (tests/test_transfer.py checks that the resolved physics are equal).
name: staircase_boom

# Planning tessellation (risk.OccupancyGrid) over the box origin .. origin + size.
grid:
  resolution: 0.25
  origin: [0.0, 0.0, 0.0]
  size: [4.0, 4.0, 6.0]
  connectivity: 26

# A switchback stairwell over two levels (+ a third flight): level 1 floor (z = 0),
# mid landing (z = 1.5), level 2 landing (z = 3.0) where the ground robot stands, and a
# flight up to a second mid landing (z = 4.5). The stair well between the flights
# (x 1..3, y 1.1..2.9) is the open middle; railings line it.
scene:
  boxes:       # axis-aligned boxes [min, max]; kind: wall | railing
    - {name: floor,      kind: wall, min: [-0.1, -0.1, -0.1], max: [4.1, 4.1, 0.0]}
    - {name: ceiling,    kind: wall, min: [-0.1, -0.1, 6.0],  max: [4.1, 4.1, 6.1]}
    - {name: wall_x0,    kind: wall, min: [-0.1, -0.1, 0.0],  max: [0.0, 4.1, 6.0]}
    - {name: wall_x1,    kind: wall, min: [4.0, -0.1, 0.0],   max: [4.1, 4.1, 6.0]}
    - {name: wall_y0,    kind: wall, min: [0.0, -0.1, 0.0],   max: [4.0, 0.0, 6.0]}
    - {name: wall_y1,    kind: wall, min: [0.0, 4.0, 0.0],    max: [4.0, 4.1, 6.0]}
    - {name: landing_m1, kind: wall, min: [3.0, 0.0, 1.3],    max: [4.0, 4.0, 1.5]}
    - {name: landing_l2, kind: wall, min: [0.0, 0.0, 2.8],    max: [1.0, 4.0, 3.0]}
    - {name: landing_m2, kind: wall, min: [3.0, 0.0, 4.3],    max: [4.0, 1.1, 4.5]}
  flights:     # stair flights: steps from (x_from, z_from) to (x_to, z_to), slab under steps
    - {name: flight_a, x: [1.0, 3.0], y: [0.0, 1.1], z: [0.0, 1.5], steps: 6, solid: true}
    - {name: flight_b, x: [3.0, 1.0], y: [2.9, 4.0], z: [1.5, 3.0], steps: 6, solid: false}
    - {name: flight_c, x: [1.0, 3.0], y: [0.0, 1.1], z: [3.0, 4.5], steps: 6, solid: false}
  railings:    # posts + top and mid rails along a line; base height may rise (stair flights)
    - {name: rail_a,  start: [1.0, 1.1, 0.0], end: [3.0, 1.1, 1.5]}
    - {name: rail_b,  start: [3.0, 2.9, 1.5], end: [1.0, 2.9, 3.0]}
    - {name: rail_c,  start: [1.0, 1.1, 3.0], end: [3.0, 1.1, 4.5]}
    - {name: rail_l2, start: [1.0, 1.1, 3.0], end: [1.0, 2.9, 3.0]}
    - {name: rail_m1, start: [3.0, 1.1, 1.5], end: [3.0, 2.9, 1.5]}
  railing:
    height: 0.9
    post_size: 0.04
    rail_size: 0.04
    post_spacing: 0.5
    mid_rail: 0.45
  slab_thickness: 0.2
  # Ground robot (marsupial carrier) on level 2: body box, tether spool exit (anchor) on its
  # mast, and the localising camera on a telescoping boom reaching over the landing edge,
  # 2.4 m above the floor. Off the anchor, so that line of sight and tether contacts are not
  # one and the same (the tether often touches an edge in full view). Anchor and camera must
  # lie in free cells.
  robot:
    min: [0.15, 1.6, 3.0]
    max: [0.6, 2.2, 3.4]
    anchor: [0.375, 1.875, 4.375]
    camera: [1.375, 2.125, 3.875]  # boom low (staircase.yaml: [0.875, 2.125, 5.375])
  poi: [1.0, 2.0, 3.2]          # sensor insertion point between the level-2 railings
  # The paper's two good viewpoints (world, m; snapped to cells). Placed by the paper's
  # account of them (Sec. V.B): each sees the point of interest, the ground robot's camera
  # sees it, and a taut tether reaches it from the anchor with no contact ("no contact points
  # are formed in either cases"). Checked by `python studies/scene_check.py`. Until 2026-12-24
  # they sat at red (2.125, 0.625, 2.375) and green (2.125, 2.125, 2.625), which meet none
  # (red) or one (green) of the three; these are the nearest cells that meet all three.
  viewpoints:
    red: [2.625, 1.375, 3.375]    # between the railings: beside and under flight C, above flight A
    green: [2.625, 2.125, 3.375]  # the open middle of the stair well
  start: [0.625, 2.125, 4.625]  # UAV initial position (above the robot)
  goal: green                   # default goal: a viewpoint name or [x, y, z]

# Physics (sim, uav, controller, tether, disturbances, failure): the defaults of
# envs.config, each with its units and reasoning in its docstring and gathered in
# docs/simulator.md. A scene file may override any of them; this one does not.
