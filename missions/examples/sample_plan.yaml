# Example: a mission whose reference comes from a QGroundControl plan (missions/examples/sample.plan:
# take-off to 2 m, a rectangle of waypoints with a hold, a loiter and a yaw to face south, landing;
# one circular exclusion fence, which becomes a vertical cylinder obstacle the first leg crosses).
# Local frame: ENU at the plan's home (x east, y north, z up) [m].
version: 1                          # [-]
name: sample_plan                   # [-]
description: Example - a QGroundControl .plan with waypoints and a circular exclusion fence (EMPC)  # [-]
tracks: uav                         # plan altitudes are of the UAV's point B [-]
# initial: omitted -> on the ground at the plan's home, psi = 0 rad (facing east)
reference:                          # the reference trajectory of the tracked point
  plan: sample.plan                 # relative to this file [path]
  cruise_speed: 0.6                 # peak horizontal speed until a DO_CHANGE_SPEED item [m/s]
  climb_speed: 0.4                  # peak climb speed [m/s]
  descent_speed: 0.3                # peak descent speed [m/s]
  yaw: head_on                      # waypoints without a yaw face the direction of travel [-]
  turn_rate: 0.8                    # peak yaw rate of turns in place at corners [rad/s]
  fence_d_star: 0.5                 # safe distance around exclusion fences [m]
obstacles: []                       # more obstacles besides the fences [-]
disturbance: []                     # [N]
noise:                              # measurement noise, Gaussian; 3-sigma values
  enabled: false                    # [-]
controller: empc                    # [-]
seed: 0                             # [-]
