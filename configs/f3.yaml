# Disturbance f3 of the paper (section 4.1): state-dependent, clipped to 0.01 (figs 3-8, 11-12).
# Proposed observer-embedded DLMPC on the tethered-net plant, as in the paper (section 4.2).
extends: base.yaml
description: "Proposed DLMPC under disturbance f3, paper section 4"
disturbance:
  kind: f3
simulation:
  plant: net
