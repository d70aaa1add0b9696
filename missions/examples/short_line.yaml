# Example: a short mission of the aircraft (chapter 4 perspective) for quick SITL checks and the
# combination matrix (docs/sitl/matrix.md): hover, a 1 m line east, hover; a light gust across the
# line and the thesis's measurement noise, so the file's world is not a calm one.
# Frames: x east, y north, z up [m].
version: 1                          # [-]
name: short_line                    # [-]
description: Example - 1 m line east at 1.5 m with a light gust and noise (quick SITL checks)  # [-]
tracks: uav                         # [-]
initial:                            # where the flight starts
  hover:                            # in hover; the plant computes the trim
    position: [0.0, 0.0, 1.5]       # B [m]
    psi: 0.0                        # [rad]
reference:                          # the reference trajectory of the tracked point
  yaw: constant                     # keep psi = 0 [-]
  segments:                         # consecutive segments, each joining the previous one
    - kind: hold                    # kind of segment [-]
      duration: 1.0                 # [s]
    - kind: line                    # kind of segment [-]
      to: [1.0, 0.0, 1.5]           # [m]
      speed: 0.5                    # peak speed [m/s]
    - kind: hold                    # kind of segment [-]
      duration: 1.0                 # [s]
obstacles: []                       # [-]
disturbance:                        # forces on the UAV's point B, inertial frame [N]
  - kind: gust                      # kind of force profile [-]
    body: uav                       # [-]
    force: [0.0, 0.3, 0.0]          # [N]
    start: 2.0                      # [s]
    rise: 1.0                       # [s]
    hold: 2.0                       # [s]
noise:                              # measurement noise, Gaussian; 3-sigma values (the thesis's defaults)
  enabled: true                     # [-]
controller: rmpc                    # [-]
seed: 1                             # [-]
