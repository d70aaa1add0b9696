# Thesis chapter 4, trajectory 2 (Figures 4.5, 4.14-4.18, RMPC + IOFL cascade): the UAV tracks a
# square-like path always head-on to it, with gusts on the UAV (Figure 4.6) and measurement noise.
# "Composed of polynomial and sinusoidal functions": straight legs and quarter-circle corners
# (corner_radius), each timed rest-to-rest; the yaw turns with the path in the corners. Sizes,
# speeds and forces are our choice reproducing the figures' shape (3 m square at 1.5 m, 0.5 m corner
# radius; gusts of 0.5 N on the 1.98 kg aircraft). Frames: x east, y north, z up [m].
version: 1                          # [-]
name: ch4_square_yaw                # [-]
description: Thesis Fig. 4.5/4.6 - head-on square with rounded corners, gusts on the UAV (RMPC)  # [-]
tracks: uav                         # [-]
initial:                            # where the flight starts
  hover:                            # in hover; the plant computes the trim
    position: [0.0, 0.0, 1.5]       # B [m]
    psi: 0.0                        # heading of the first leg (+x) [rad]
duration: 60.0                      # [s] (the reference ends at 51.7 s)
reference:                          # the reference trajectory of the tracked point
  yaw: head_on                      # psi = heading of the path's horizontal tangent [-]
  turn_rate: 1.0                    # peak yaw rate of inserted turns in place [rad/s] (none here)
  segments:                         # consecutive segments, each joining the previous one
    - kind: hold                    # kind of segment [-]
      duration: 3.0                 # [s]
    - kind: square                  # kind of segment [-]
      side: 3.0                     # [m]
      corner_radius: 0.5            # quarter-circle corners [m]
      direction: ccw                # [-]
      heading: 0.0                  # first leg along +x [rad]
      speed: 0.6                    # peak speed on each leg and corner [m/s]
    - kind: hold                    # kind of segment [-]
      duration: 3.0                 # [s]
obstacles: []                       # [-]
disturbance:                        # forces on the UAV's point B, inertial frame (Figure 4.6) [N]
  - kind: gust                      # kind of force profile [-]
    body: uav                       # [-]
    force: [0.5, 0.0, 0.0]          # [N]
    start: 8.0                      # [s]
    rise: 2.0                       # [s]
    hold: 8.0                       # [s]
  - kind: gust                      # kind of force profile [-]
    body: uav                       # [-]
    force: [0.0, 0.5, 0.0]          # [N]
    start: 25.0                     # [s]
    rise: 2.0                       # [s]
    hold: 8.0                       # [s]
  - kind: gust                      # kind of force profile [-]
    body: uav                       # [-]
    force: [-0.3, -0.3, 0.0]        # [N]
    start: 40.0                     # [s]
    rise: 1.0                       # [s]
    hold: 0.0                       # a single pulse [s]
noise:                              # measurement noise, Gaussian; 3-sigma values
  enabled: true                     # [-]
  position_3sigma: 0.15             # [m]
  angle_3sigma: 0.02                # [rad]
  velocity_3sigma: 0.01             # [m/s]
  angular_rate_3sigma: 0.02         # [rad/s]
controller: rmpc                    # [-]
controller_overrides: {}            # [plain values]
seed: 4                             # [-]
