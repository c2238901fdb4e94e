# Figure 14 (section 4.2): the second reference trajectory, 150 s.
extends: paper.yaml
name: fig14
description: "Fig 14: trajectory 2, 150 s"
reference:
  name: trajectory2
simulation:
  duration_s: 150.0
