# Disturbance f1 of the paper (section 4.1): random, uniform on (-0.005, 0.005) per axis (figs 11-12).
# Proposed observer-embedded DLMPC on the tethered-net plant, as in the paper (section 4.2).
extends: base.yaml
description: "Proposed DLMPC under disturbance f1, paper section 4"
disturbance:
  kind: f1
simulation:
  plant: net
