# Figures 3-7 (section 4.2): proposed DLMPC under f3 with the net: 3D trajectories (fig 3),
# net snapshots (fig 4), centre error (fig 5), formation errors (fig 6), estimation errors (fig 7).
extends: paper.yaml
name: fig03-07
description: "Figs 3-7: proposed DLMPC, f3, tethered net"
