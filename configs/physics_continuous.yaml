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
