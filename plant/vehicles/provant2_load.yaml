# PROVANT-2 tilt-rotor UAV carrying a load on a rope: Table A.1 of Santos (2018).
# Frames (thesis convention): inertial frame z up, body frame B at the aircraft's geometric centre,
# x forward, y left, z up.  C_1..C_3 sit at the centres of mass of the main body and of the right /
# left thruster groups; the load (body 4) hangs at the end of the rope, hinged at B.
name: provant2_load
gravity: 9.81                       # g, magnitude of the gravitational acceleration [m/s^2]; g^I = [0, 0, -g]

main_body:                          # body C_1
  mass: 1.70249                     # m_1 [kg]
  d_B: [-0.00433, 0.00060, -0.04559]  # d_C1^B, centre of mass in B [m]
  inertia:                          # I_1, about C_1 in C_1 axes [kg m^2]
    - [3697.66749e-6,    0.36342e-6,   -9.51029e-6]
    - [   0.36342e-6,  840.10403e-6,    0.61804e-6]
    - [  -9.51029e-6,    0.61804e-6, 3865.05354e-6]

right_thruster:                     # body C_2, tilts by alpha_R about its y axis, canted by -beta about x^B
  mass: 0.13973                     # m_2 [kg]
  d_B: [0.00002, -0.27761, 0.05493] # d_C2^B, centre of mass and rotor centre in B [m]
  inertia:                          # I_2, about C_2 in C_2 axes [kg m^2]
    - [441.68245e-6,   0.0,           0.0]
    - [  0.0,        441.67985e-6,  -1.07006e-6]
    - [  0.0,         -1.07006e-6,   0.64418e-6]

left_thruster:                      # body C_3, tilts by alpha_L about its y axis, canted by +beta about x^B
  mass: 0.13973                     # m_3 [kg]
  d_B: [0.00077, 0.27761, 0.05493]  # d_C3^B, centre of mass and rotor centre in B [m]
  inertia:                          # I_3, about C_3 in C_3 axes [kg m^2]
    - [441.68245e-6,   0.0,           0.0]
    - [  0.0,        441.67985e-6,   1.07006e-6]
    - [  0.0,          1.07006e-6,   0.64418e-6]

load:                               # body C_4 = the suspended load L
  mass: 0.09                        # m_4 = m_L [kg]
  inertia:                          # I_4 = I_L, about the load's centre of mass [kg m^2]
    - [2.645e-6, 0.0,      0.0]
    - [0.0,      2.645e-6, 0.0]
    - [0.0,      0.0,      2.645e-6]

rope:
  length: 1.0                       # l, from the hinge at B to the load's centre of mass [m]
  friction: 0.005                   # mu_gamma, viscous friction of the two hinge joints [N m/(rad/s)]

rotors:
  k_tau: 1.7e-7                     # k_tau, propeller drag-torque coefficient [N m s^2]
  b: 9.5e-6                         # b, propeller thrust coefficient [N s^2]
  beta_deg: 5.0                     # beta, fixed cant of the thruster groups about x^B [deg]
  spin_R: 1                         # lambda_R, sense of rotation of the right rotor (+1 / -1) [-]
  spin_L: -1                        # lambda_L, sense of rotation of the left rotor (+1 / -1) [-]
  thrust_moments: printed           # printed: the moments of (A.27) as printed (reproduce (4.86));
                                    # exact: thrust at each rotor centre with the full lever arm and
                                    # drag torque along each rotor axis (see README, notes)

limits:
  f_R: [0.0, 15.0]                  # right thrust [N]
  f_L: [0.0, 15.0]                  # left thrust [N]
  tau_alpha_R: [-2.0, 2.0]          # right servo torque [N m]
  tau_alpha_L: [-2.0, 2.0]          # left servo torque [N m]

ground:
  clearance: 0.10                   # height of B above the ground when the aircraft rests on its gear [m]
                                    # (not in the thesis; chosen for the PROVANT-2's landing gear)
  max_touchdown_speed: 1.0          # faster vertical touchdown of the aircraft is a ground impact [m/s]
  max_touchdown_tilt: 0.35          # larger |phi| or |theta| at touchdown is a ground impact [rad]

aerodynamics:                       # quadratic drag in wind, F = -rho C_D A |v_r| v_r / 2 (not in the thesis;
                                    # used only by missions with a `turbulence` disturbance; see docs/decisions.md)
  air_density: 1.225                # rho, ISA sea level [kg/m^3]
  aircraft_drag_area: [0.040, 0.030, 0.120]  # C_D A along the body axes x, y, z [m^2]: our estimate for the
                                    # PROVANT-2 (fuselage and nacelles ~0.04 m^2 seen from ahead, rotor disks
                                    # and arms ~0.12 m^2 seen from above, C_D ~ 1); acts at B
  load_drag_area: 0.0037            # C_D A of the load [m^2]: a 5 cm radius sphere, C_D = 0.47

body:                               # the vehicle's extent for obstacles (collision check, clearance, the
                                    # obstacle-avoiding MPCs); not in Table A.1, the radii are our choice
  points:                           # balls fixed in the body frame B (they do not move when the thrusters tilt)
    - name: B                       # the geometric centre; its ball holds the main body and the inner arms
      at: [0.0, 0.0, 0.0]           # position in B [m] (the first point must be B at the origin)
      radius: 0.15                  # [m] (0.15 + 0.127 >= 0.278: it meets the propeller balls along the arms)
    - name: rotor_R                 # the right rotor centre
      at: right_thruster            # d_C2^B of right_thruster above (a body's name stands for its d_B)
      radius: 0.127                 # propeller radius (10 in propellers) [m]
    - name: rotor_L                 # the left rotor centre
      at: left_thruster             # d_C3^B
      radius: 0.127                 # [m]
  load_radius: 0.0086               # the load as a solid ball of m_4 and I_4 (Table A.1): sqrt(5 I_4 / (2 m_4)) [m]
