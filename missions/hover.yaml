# Default mission of `tiltrotor fly`: hover holding position with the load (a regulation test).
# Frames: thesis inertial frame, x east, y north, z up [m]; z = 0 is the ground. Angles in rad.
version: 1                          # mission file format version [-]
name: hover                         # short name [-]
description: Hover 20 s holding position with the load 1 m above the ground (LTI-MPC)  # one line [-]
# vehicle: ../plant/vehicles/provant2_load.yaml   # vehicle file [path]; default: the shipped PROVANT-2 with load
# rope_length: 1.0                  # override of the vehicle's rope length l [m]
tracks: load                        # the reference is for the load's centre (chapter 3 perspective) [-]
initial:                            # where the flight starts
  hover:                            # start in hover (the plant computes the trim)
    position: [0.0, 0.0, 1.0]       # load centre [m]; B hangs the rope length above it (z = 2.0 m)
    psi: 0.0                        # yaw [rad]
duration: 20.0                      # simulated time [s]
reference:                          # the reference trajectory of the tracked point
  yaw: constant                     # keep the yaw (psi = 0 rad) [-]
  segments:                         # consecutive segments, each joining the previous one
    - kind: hold                    # hover at the start point
      duration: 20.0                # [s]
obstacles: []                       # none [-]
disturbance: []                     # no external forces [N]
noise:                              # measurement noise, Gaussian; 3-sigma values
  enabled: false                    # no measurement noise (3-sigma values: thesis defaults) [-]
controller: lti-mpc                 # LTI-MPC of section 3.1 [-]
controller_overrides: {}            # controller parameters to change [plain values]
seed: 0                             # seed of the run's random generator [-]
