# Sensitivity of the proposed method to the amplitude of f3 (scale of the clipped profile;
# fbar follows automatically).
extends: paper.yaml
name: sens-amplitude
description: "Sensitivity: f3 amplitude scale in {0.25, 0.5, 1}"
grid:
  disturbance.f3.scale: [0.25, 0.5, 1.0]
