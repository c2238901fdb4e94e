# Monte Carlo example: the proposed DLMPC under f1 over 20 disturbance seeds, with the
# initial position of spacecraft 4 dispersed and two f1 amplitudes.
#   tsnr sweep configs/sweeps/seeds_f1.yaml --jobs 2 && tsnr report results/sweeps/seeds_f1
extends: ../f1.yaml
name: seeds-f1
simulation:
  duration_s: 30.0
grid:
  disturbance.f1.amplitude_mps2: [0.0025, 0.005]
monte_carlo:
  samples: 20
  seed: 2026
  vary_seed: true
  draws:
    formation.initial_positions_m.3.0: {uniform: [0.0, 1.0]}
