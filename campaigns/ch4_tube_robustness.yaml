# Chapter 4's tube MPCs (the RMPC and the REMPC over the Appendix B inner loop) against the chapter 3
# MPCs on the gusty head-on square (ch4_square_yaw: gusts of 0.5 N on the aircraft, measurement
# noise), with the plant spread the way a real vehicle differs from its model: rope length and load
# mass (the thesis treats the load as the tube's disturbance), aircraft mass and inertia, stronger or
# weaker gusts, and wind (a mean wind and Dryden turbulence up to MIL-HDBK-1797's "light"). The
# controllers are designed for the nominal vehicle; only the flown plant is perturbed.
# Run: tiltrotor campaign campaigns/ch4_tube_robustness.yaml  (64 flights; see docs/campaigns.md)
version: 1
name: ch4_tube_robustness
description: RMPC and REMPC vs the chapter 3 MPCs on the gusty square, rope and mass spread, wind turbulence
seed: 2018                          # the perturbation draws [-]
missions: [ch4_square_yaw]          # shipped mission (thesis Fig. 4.5/4.6)
controllers: [rmpc, rempc, lti-mpc, ltv-mpc]
seeds: {start: 0, count: 8}         # flight seeds: measurement noise and turbulence [-]
draws: 2                            # perturbation draws per seed [-]
wall_limit_s: 1800                  # one flight's wall-clock limit [s]
perturbations:
  rope_length: {kind: uniform, low: 0.8, high: 1.2}                   # l +-20 % [m]
  load_mass: {kind: normal, mean: 0.09, std: 0.02, low: 0.045, high: 0.18}  # m_L [kg]
  aircraft_mass_scale: {kind: uniform, low: 0.95, high: 1.05}         # on m_1..m_3 [-]
  aircraft_inertia_scale: {kind: uniform, low: 0.9, high: 1.1}        # on I_1..I_3 [-]
  gust_scale: {kind: uniform, low: 0.75, high: 1.5}                   # on the mission's gusts [-]
  turbulence_intensity: {kind: choice, values: [0.0, 3.86, 7.72]}     # W_20: none, half light, light [m/s]
  mean_wind_speed: {kind: uniform, low: 0.0, high: 2.0}               # [m/s]
  mean_wind_direction_deg: {kind: uniform, low: 0.0, high: 360.0}     # where the air moves to [deg]
