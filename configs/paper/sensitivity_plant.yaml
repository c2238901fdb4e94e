# Observer embedding on the tethered-net plant against the discrete model plant: does the
# net's unmodelled tension change what the embedding buys?
extends: paper.yaml
name: sens-plant
description: "Sensitivity: observer embedding on/off, net vs discrete plant"
grid:
  simulation.plant: [net, discrete]
  controller.embedding: [true, false]
