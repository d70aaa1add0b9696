# Thesis chapter 3, trajectory 2 (Figure 3.2, scenario 2, LTV-MPC): vertical take-off with the load
# on the ground, straight lines with changes of direction and yaw, vertical landing. During the first
# seconds the UAV climbs while the load still rests on the ground (the rope length grows until it is
# taut, Figure 3.12); at the end the load touches down first. The reference is of the load's centre
# throughout, so it climbs from z = 0 at once: until the rope is taut it cannot be followed, which is
# what the LTV-MPC's time-varying rope length l_k handles. Values are our choice reproducing the
# figure's shape (take-off in 6 s, three 3 m legs with quarter-turn yaw ramps, landing in 10 s);
# frames x east, y north, z up [m]. Gusts on the load as in Figure 3.3; noise on (the thesis's
# Figure 3.14 shows noisy inputs).
version: 1                          # [-]
name: ch3_takeoff_yaw_landing       # [-]
description: Thesis Fig. 3.2 - take-off with the load on the ground, lines with yaw changes, landing (LTV-MPC)  # [-]
tracks: load                        # [-]
initial:                            # where the flight starts
  ground:                           # aircraft on its gear (B at 0.10 m), load on the ground below it
    x: 0.0                          # [m]
    y: 0.0                          # [m]
    psi: 0.0                        # yaw [rad]
duration: 85.0                      # [s] (the reference ends at 80 s)
reference:                          # the reference trajectory of the tracked point
  yaw: constant                     # default: keep the yaw; the legs below ramp it [-]
  segments:                         # consecutive segments, each joining the previous one
    - kind: takeoff                 # vertical climb of the load's reference
      altitude: 1.0                 # load centre [m] (B near 2.0 m)
      duration: 6.0                 # [s]
    - kind: hold                    # kind of segment [-]
      duration: 4.0                 # [s]
    - kind: line                    # leg 1 along +x, no yaw change
      to: [3.0, 0.0, 1.0]           # [m]
      duration: 12.0                # [s]
    - kind: line                    # leg 2 along +y while turning to face north
      to: [3.0, 3.0, 1.5]           # [m] (climbing 0.5 m)
      duration: 12.0                # [s]
      yaw: {kind: ramp, target: 1.5707963267948966}   # psi -> pi/2 over the leg [rad]
    - kind: line                    # leg 3 along -x while turning to face west
      to: [0.0, 3.0, 1.5]           # [m]
      duration: 12.0                # [s]
      yaw: {kind: ramp, target: 3.141592653589793}    # psi -> pi [rad]
    - kind: line                    # back to above the start, turning back to psi = pi/2
      to: [0.0, 0.0, 1.0]           # [m]
      duration: 12.0                # [s]
      yaw: {kind: ramp, target: 1.5707963267948966, duration: 8.0}   # [rad], over the first 8 s [s]
    - kind: hold                    # kind of segment [-]
      duration: 12.0                # [s]
    - kind: land                    # vertical descent until the load rests on the ground (z = 0)
      duration: 10.0                # [s]
obstacles: []                       # [-]
disturbance:                        # forces on the load (Figure 3.3) [N]
  - kind: gust                      # kind of force profile [-]
    body: load                      # [-]
    force: [0.08, 0.0, 0.0]         # [N]
    start: 20.0                     # [s]
    rise: 2.0                       # [s]
    hold: 6.0                       # [s]
  - kind: gust                      # kind of force profile [-]
    body: load                      # [-]
    force: [0.0, 0.08, 0.0]         # [N]
    start: 44.0                     # [s]
    rise: 2.0                       # [s]
    hold: 6.0                       # [s]
noise:                              # measurement noise, Gaussian; 3-sigma values
  enabled: true                     # Gaussian measurement noise, thesis 3-sigma values below [-]
  position_3sigma: 0.15             # [m]
  angle_3sigma: 0.02                # [rad]
  velocity_3sigma: 0.01             # [m/s]
  angular_rate_3sigma: 0.02         # [rad/s]
controller: ltv-mpc                 # only the LTV-MPC copes with yaw and the varying rope length [-]
controller_overrides: {}            # [plain values]
seed: 2                             # [-]
