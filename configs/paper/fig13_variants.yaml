# Figure 13 (section 4.2): the proposed DLMPC against standard DLMPC without disturbance
# compensation (dlmpc-nominal), plain DMPC and the auxiliary feedback law.
extends: paper.yaml
name: fig13
description: "Fig 13: dlmpc vs dlmpc-nominal vs dmpc vs auxiliary"
grid:
  controller.variant: [dlmpc, dlmpc-nominal, dmpc, auxiliary]
