# Thesis chapter 4, trajectory 1 (Figure 4.4): the UAV flies straight along X through three
# spherical obstacles; the EMPC (Figures 4.7-4.9) and the REMPC (Figures 4.19-4.21) find a
# collision-free path. The reference goes through the spheres on purpose. The safe distance
# d* = 0.5 m is the thesis's (section 4.4.4); the sphere positions and radii are our choice
# reproducing Figure 4.4's shape (three spheres on the line, the last slightly lower, so the EMPC
# passes the first two sideways and the last one over the top). Measurement noise on (section
# 4.4.3). Frames: x east, y north, z up [m].
version: 1                          # [-]
name: ch4_obstacles                 # [-]
description: Thesis Fig. 4.4 - straight flight along x through three spherical obstacles (EMPC/REMPC)  # [-]
tracks: uav                         # reference positions are of the UAV's point B [-]
initial:                            # where the flight starts
  hover:                            # in hover; the plant computes the trim
    position: [0.0, 0.0, 1.5]       # B [m] (the load hangs at 0.5 m)
    psi: 0.0                        # [rad]
duration: 40.0                      # [s] (the reference ends at 36 s)
reference:                          # the reference trajectory of the tracked point
  yaw: constant                     # no yaw motion (the EMPC does not regulate yaw) [-]
  segments:                         # consecutive segments, each joining the previous one
    - kind: hold                    # kind of segment [-]
      duration: 3.0                 # [s]
    - kind: line                    # 10 m along +x
      to: [10.0, 0.0, 1.5]          # [m]
      duration: 30.0                # [s] (peak speed 0.82 m/s)
    - kind: hold                    # kind of segment [-]
      duration: 3.0                 # [s]
obstacles:                          # no-fly zones [m]
  - kind: sphere                    # kind of obstacle [-]
    centre: [2.5, 0.05, 1.5]        # [m]
    radius: 0.4                     # [m]
    d_star: 0.5                     # safe distance d_l^* of (4.7) [m]
  - kind: sphere                    # kind of obstacle [-]
    centre: [5.0, -0.05, 1.5]       # [m]
    radius: 0.4                     # [m]
    d_star: 0.5                     # [m]
  - kind: sphere                    # kind of obstacle [-]
    centre: [7.5, 0.0, 1.25]        # [m]
    radius: 0.45                    # [m]
    d_star: 0.5                     # [m]
disturbance: []                     # [N]
noise:                              # measurement noise, Gaussian; 3-sigma values
  enabled: true                     # [-]
  position_3sigma: 0.15             # [m]
  angle_3sigma: 0.02                # [rad]
  velocity_3sigma: 0.01             # [m/s]
  angular_rate_3sigma: 0.02         # [rad/s]
controller: empc                    # or rempc (cascade, planar avoidance) [-]
controller_overrides: {}            # [plain values]
seed: 3                             # [-]
