# Figure 9 (section 4.2): a communication delay of 2 control steps against none.
extends: paper.yaml
name: fig09
description: "Fig 9: communication delay 0 vs 2 steps"
grid:
  communication.delay_steps: [0, 2]
