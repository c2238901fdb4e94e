# Sensitivity of the proposed method to the prediction horizon N (not in the paper):
# with |u| <= 0.02 m/s^2 an agent moves only millimetres within the paper's 0.6 s horizon
# (SPEC 7), so the distance constraints see too little of the future. N in {6, 12, 24, 48}.
extends: paper.yaml
name: sens-horizon
description: "Sensitivity: horizon N in {6, 12, 24, 48}"
grid:
  controller.horizon: [6, 12, 24, 48]
