# Written by docs/results/generate.py: ch3_square with noise.enabled: true (scenario 3).
# Thesis chapter 3, trajectory 1 (Figure 3.1): the suspended load tracks a square-like path with no
# yaw motion, with gusts on the load (Figure 3.3). Scenario 1 (LTI-MPC vs LTV-MPC, Table 3.1) runs it
# without noise; scenario 3 runs it with the short-horizon LTI-MPC (N_p = 2, N_c = 1): set
# `controller: lti-mpc-short`. To add the measurement noise of section 3.3.1 set `noise.enabled: true`.
# The thesis gives the path and the disturbance only as figures; the values below are our choice to
# reproduce their shape (a 2 m square at 1.5 m, 0.5 m/s peak speed; three sustained gusts of
# 0.05-0.1 N, "low at a first glance" next to the 0.09 kg load). Frames: x east, y north, z up [m].
version: 1                          # format version [-]
name: ch3_square_noise                    # [-]
description: Thesis Fig. 3.1/3.3 - the load tracks a 2 m square at constant yaw, gusts on the load  # [-]
tracks: load                        # reference positions are of the load's centre [-]
initial:                            # where the flight starts
  hover:                            # in hover; the plant computes the trim
    position: [0.0, 0.0, 1.5]       # load centre [m] (B at 2.5 m)
    psi: 0.0                        # yaw [rad]
duration: 60.0                      # simulated time [s] (the reference ends at 48.8 s)
reference:                          # the reference trajectory of the tracked point
  yaw: constant                     # no yaw motion: psi stays 0 rad [-]
  segments:                         # consecutive segments, each joining the previous one
    - kind: hold                    # settle in hover
      duration: 3.0                 # [s]
    - kind: square                  # four straight legs, rest-to-rest (smootherstep) timing
      side: 2.0                     # side length [m]
      corner_radius: 0.0            # sharp corners: the load stops at each corner [m]
      direction: ccw                # counter-clockwise seen from above [-]
      heading: 0.0                  # first leg along +x [rad]
      duration: 40.0                # one lap [s] (10 s per leg, peak speed 0.49 m/s)
    - kind: hold                    # settle at the end
      duration: 5.8                 # [s]
obstacles: []                       # [-]
disturbance:                        # forces on the load, inertial frame (Figure 3.3) [N]
  - kind: gust                      # sustained gust along +x while on the first legs
    body: load                      # acts on the load [-]
    force: [0.1, 0.0, 0.0]          # peak force [N]
    start: 8.0                      # [s]
    rise: 2.0                       # 1-cosine rise time [s]
    hold: 8.0                       # time at the peak [s]
    fall: 2.0                       # 1-cosine fall time [s]
  - kind: gust                      # sustained gust along -y on the third leg
    body: load                      # [-]
    force: [0.0, -0.1, 0.0]         # [N]
    start: 24.0                     # [s]
    rise: 2.0                       # [s]
    hold: 8.0                       # [s]
    fall: 2.0                       # [s]
  - kind: gust                      # a downward pulse near the end
    body: load                      # [-]
    force: [0.0, 0.0, -0.05]        # [N]
    start: 38.0                     # [s]
    rise: 1.5                       # [s]
    hold: 3.0                       # [s]
noise:                              # measurement noise, Gaussian; 3-sigma values
  enabled: true                     # scenario 1: off; true for the noisy runs [-]
  position_3sigma: 0.15             # [m]
  angle_3sigma: 0.02                # [rad]
  velocity_3sigma: 0.01             # [m/s]
  angular_rate_3sigma: 0.02         # [rad/s]
controller: lti-mpc                 # scenario 1 compares lti-mpc and ltv-mpc; scenario 3: lti-mpc-short [-]
controller_overrides: {}            # [plain values]
seed: 1                             # [-]
