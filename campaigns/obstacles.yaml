# The obstacle-avoiding MPCs of chapter 4 (the whole-body EMPC and the tube REMPC) through the three
# spheres of Fig. 4.4 (ch4_obstacles), with the spheres moved at random (each sphere's horizontal
# position jittered by about 15 cm; the controllers get the moved spheres: they are the scenario)
# and the measurement noise between half and twice the thesis's (section 4.4.3).
# Run: tiltrotor campaign campaigns/obstacles.yaml  (32 flights; see docs/campaigns.md)
version: 1
name: obstacles
description: EMPC and REMPC through the three spheres of Fig. 4.4, sphere positions jittered, noise spread
seed: 44                            # the perturbation draws [-]
missions: [ch4_obstacles]           # shipped mission (thesis Fig. 4.4)
controllers: [empc, rempc]
seeds: {start: 0, count: 8}         # flight seeds: measurement noise [-]
draws: 2                            # perturbation draws per seed [-]
wall_limit_s: 1800                  # one flight's wall-clock limit [s]
perturbations:
  obstacle_jitter: {kind: normal, mean: 0.0, std: 0.15, low: -0.4, high: 0.4}   # dx, dy of every sphere [m]
  noise_scale: {kind: uniform, low: 0.5, high: 2.0}                            # on the 3-sigma values [-]
