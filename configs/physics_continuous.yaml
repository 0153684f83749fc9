# Overlay: the continuous-flight simulator (issue 17) on top of a scene file, e.g.
#   load_config("configs/staircase.yaml", overlay="configs/physics_continuous.yaml")
# or --physics configs/physics_continuous.yaml in the benchmarks that take it. It becomes
# the default (merged into staircase.yaml, the "stop" simulator deleted) once every number
# in the README has been re-measured on it. Reasoning of each value: envs/config.py.
sim:
  flight: continuous
  move_time: 0.5
  acceptance_radius: 0.1
  reference_tau: 0.1
disturbances:
  turn_gain: 0.0      # no disturbance is computed from a lattice feature
  accel_gain: 0.0
  loc_latency: 0.1    # [s] age of the camera tracker's position fix
  # The one difficulty knob, set once on the two viewpoint paths (100 trials each,
  # seeds 0-99): 1.0 -> green 0.08, red 0.57 (60 trials); 1.2 -> 0.13, 0.74; 1.3 -> 0.12,
  # 0.81; 1.5 -> 0.35, 0.97 (60). No level puts both in the paper's 20-80%: green reaches
  # 0.2 only where red is above 0.9. 1.25 keeps red in range and green as near it as that allows.
  turbulence_level: 1.25
