# Figure 10 (section 4.2): observer gain A_psi = gamma I6 with gamma in {0.1, 0.5, 1}.
extends: paper.yaml
name: fig10
description: "Fig 10: estimation errors for A_psi = gamma I, gamma in {0.1, 0.5, 1}"
grid:
  observer.a_psi: [0.1, 0.5, 1.0]
