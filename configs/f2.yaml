# Disturbance f2 of the paper (section 4.1): time-varying (figs 11-12).
# Proposed observer-embedded DLMPC on the tethered-net plant, as in the paper (section 4.2).
extends: base.yaml
description: "Proposed DLMPC under disturbance f2, paper section 4"
disturbance:
  kind: f2
simulation:
  plant: net
