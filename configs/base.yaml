# The paper's simulation set-up: Wang et al., Appl. Sci. 2026, 16, 4344, section 4.1,
# with the reconstructions of ../shared/SPEC.md section 12 (signs of the initial states,
# observer C_psi = -0.75 I, D_psi = -A). Every other config extends this file.
description: "Paper section 4.1 set-up: 4 spacecraft, chain topology, trajectory 1, 100 s"
simulation:
  dt_s: 0.1
  duration_s: 100.0
  seed: 0
  plant: discrete
  orbit_rate_radps: 7.2388e-5
topology:
  # rows: nodes 0 (virtual leader) .. 4; a_ij = 1 when i receives from j
  adjacency:
    - [0, 0, 0, 0, 0]
    - [0, 0, 1, 0, 0]
    - [0, 1, 0, 1, 0]
    - [0, 0, 1, 0, 1]
    - [1, 0, 0, 1, 0]
formation:
  offsets_m: [[0, -6, 6], [0, -6, -6], [0, 6, -6], [0, 6, 6]]
  initial_positions_m: [[0, -6, 5], [0, -5, -5.5], [0, 6, -5], [0.5, 5, 5]]
reference:
  name: trajectory1
disturbance:
  kind: f3
  fbar_mps2: auto
observer:
  a_psi: 0.5
  b_psi: 0.1
  c_psi: -0.75
  d_psi: -A
controller:
  variant: dlmpc
  horizon: 6
  # auxiliary gain K = [9.4 I3, 10.4 I3]: the schema's default (gain_position / gain_velocity,
  # or aux_bandwidth_radps = 3.066 with the default damping); not written here, so that a
  # config extending this file may give the law as a bandwidth instead
  Q: 5.0
  R: 1.0
  P: 5.0
  Q_e: 1.0
  Q_chi: 1.0
  u_max_mps2: 0.02
safety:
  r_min_m: 10.0
  r_max_m: 15.0
  tightening: none
communication:
  delay_steps: 0
