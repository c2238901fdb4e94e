# The default `tsnr audit`: which of the paper's nine claims (section 4; Wang et al. 2026)
# hang on a choice the paper leaves open, and which single parameter, changed, makes a
# claim that fails hold. Every claim is judged on its own figure config's runs (as
# `tsnr reproduce` judges it) with one axis moved at a time; the maps move two.
# provenance: paper = a value the paper states (section 4.1, table 1); ours = a choice the
# paper leaves open (SPEC 12 and the schema's defaults); reconstruction = the other
# reading of garbled text (SPEC 12), skipped where it gives a config the checks refuse.
# Not an axis: the towing cables' mass split, which SPEC 9 fixes (half to the corner node,
# half to the spacecraft) rather than leaving as a choice.
claims: [1, 2, 3, 4, 5, 6, 7, 8, 9]
axes:
  # not in the paper; the verdicts on the net depend on it (SPEC 9)
  net.spacecraft_mass_kg: {values: [5, 20, 60, 200], provenance: ours}
  # the paper's K = [9.4 I3, 10.4 I3] is w = sqrt(9.4) = 3.066 rad/s at damping 1.696 (SPEC 6);
  # 5 rad/s is about the largest w for which A - B K stays Schur at T = 0.1 s
  controller.aux_bandwidth_radps: {values: [0.3, 1.0, 3.066, 5.0], provenance: paper, base: 3.066}
  controller.u_max_mps2: {values: [0.005, 0.02, 0.05, 0.2], provenance: paper}
  controller.horizon: {values: [2, 6, 20], provenance: paper}
  # not given in the paper; the schema's default 5 I6 (SPEC 7)
  controller.P: {values: [0.5, 5.0, 50.0], provenance: ours}
  # f3's own bound is 0.01 sqrt(3) = 0.01732 m/s^2 ('auto' in the figure configs)
  disturbance.fbar_mps2: {values: [0.002, 0.01732, 0.17], provenance: ours, base: 0.01732}
  controller.on_infeasible: {values: [relax-contraction, auxiliary], provenance: ours}
  controller.relax_penalty: {values: [1.0e+3, 1.0e+5, 1.0e+7], provenance: ours}
  net.damping_ratio: {values: [0.01, 0.1, 1.0], provenance: paper}
  # is a verdict the method's or the net's?
  simulation.plant: {values: [net, continuous, discrete], provenance: ours}
  communication.delay_steps: {values: [0, 1, 2, 4], provenance: paper}
  # the observer's gamma, A_psi = gamma I6 (fig 10)
  observer.a_psi: {values: [0.05, 0.5, 1.0], provenance: paper}
  net.substep_safety: {values: [0.09, 0.3, 0.9], provenance: ours}
  # printed C_psi = 0.75 I (SPEC 12: -0.75 keeps A_chi Schur for every gamma of fig 10)
  observer.c_psi: {values: [-0.75, 0.75], provenance: reconstruction}
maps:
  - {axes: [net.spacecraft_mass_kg, controller.aux_bandwidth_radps], claims: [1, 2, 7]}
  - {axes: [controller.u_max_mps2, net.spacecraft_mass_kg], claims: [1, 2, 7]}
  - {axes: [controller.aux_bandwidth_radps, controller.u_max_mps2], claims: [1, 2, 7]}
