# Disturbance f2 of the paper (section 4.1): time-varying (figs 11-12).
# Proposed observer-embedded DLMPC; the paper's simulations use the tethered-net plant.
extends: base.yaml
description: "Proposed DLMPC under disturbance f2, paper section 4"
disturbance:
  kind: f2
simulation:
  plant: discrete
