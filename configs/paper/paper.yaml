# Common set-up of every figure of the paper's section 4 (Wang et al. 2026): the base
# scenario of section 4.1 on the tethered-net plant (section 4.2 simulates the net with a
# lumped-mass model), disturbance f3 and the proposed observer-embedded DLMPC.
extends: ../base.yaml
simulation:
  plant: net
disturbance:
  kind: f3
controller:
  variant: dlmpc
