# Figures 11-12 (section 4.2): estimation and tracking errors under the random (f1),
# time-varying (f2) and state-dependent (f3) disturbances.
extends: paper.yaml
name: fig11-12
description: "Figs 11-12: disturbances f1, f2, f3"
grid:
  disturbance.kind: [f1, f2, f3]
