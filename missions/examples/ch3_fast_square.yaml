# A user pushing the chapter 3 vehicle (issue 15): the thesis square of Figure 3.1 flown at twice
# its speed (20 s per lap instead of 40, two laps, sharp corners: 1 m/s peak speed) with the LTV-MPC,
# and the load's position-error bound of (3.48) tightened from 1 m to 0.15 m ("track within 15 cm").
# The state-error rows of (3.45) then bind at most steps (the slack of their exact penalty is
# positive at about 40 % of the steps, a row is active at about 70 %): with the thesis's hard rows
# the QP is infeasible within a second and the flight is lost; with the soft rows of
# controllers.linear.soft it completes and tracks better than with the 1 m bound (`tiltrotor bench
# --mission ch3_fast_square` reports the share of steps with active rows). No gusts, no noise.
# Frames: x east, y north, z up [m].
version: 1                          # format version [-]
name: ch3_fast_square               # [-]
description: The thesis square at twice its speed, load position error bounded to 0.15 m (constraints bind)  # [-]
tracks: load                        # reference positions are of the load's centre [-]
initial:                            # where the flight starts
  hover:                            # in hover; the plant computes the trim
    position: [0.0, 0.0, 1.5]       # load centre [m] (B at 2.5 m)
    psi: 0.0                        # yaw [rad]
duration: 43.0                      # simulated time [s]
reference:                          # the reference trajectory of the tracked point
  yaw: constant                     # no yaw motion: psi stays 0 rad [-]
  segments:                         # consecutive segments, each joining the previous one
    - kind: hold                    # settle in hover
      duration: 1.0                 # [s]
    - kind: square                  # four straight legs, rest-to-rest (smootherstep) timing
      side: 2.0                     # side length [m]
      corner_radius: 0.0            # sharp corners: the load stops at each corner [m]
      direction: ccw                # counter-clockwise seen from above [-]
      heading: 0.0                  # first leg along +x [rad]
      laps: 2                       # [-]
      duration: 20.0                # one lap [s] (5 s per leg, peak speed 0.98 m/s)
    - kind: hold                    # settle at the end
      duration: 2.0                 # [s]
obstacles: []                       # [-]
disturbance: []                     # [N]
noise:                              # measurement noise, Gaussian; 3-sigma values
  enabled: false                    # [-]
controller: ltv-mpc                 # section 3.2 [-]
controller_overrides:               # [plain values]
  position_error: 0.15              # |x_L - x_tr| etc. bound of (3.48) [m] (thesis: 1.0)
seed: 1                             # [-]
