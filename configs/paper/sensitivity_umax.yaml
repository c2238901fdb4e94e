# Sensitivity of the proposed method to the input bound u_max (paper: 0.02 m/s^2).
extends: paper.yaml
name: sens-umax
description: "Sensitivity: input bound u_max in {0.02, 0.05, 0.1} m/s^2"
grid:
  controller.u_max_mps2: [0.02, 0.05, 0.1]
