# Ablation of the dlmpc-certified variant (README, "dlmpc-certified"): the full design, then
# each of its ingredients switched off alone: on the discrete plant under the paper's f3
# disturbance and on the tethered net (20 kg) under f2, where the full design meets its
# targets (section 4.1 set-up, 100 s; README table).
#   tsnr run configs/ablation_certified.yaml --jobs 2 && tsnr report results/ablation-*.h5
extends: f3.yaml
name: ablation
description: "dlmpc-certified: each ingredient switched off alone, discrete plant f3 and net f2"
controller:
  variant: dlmpc-certified
zip:
  simulation.plant: [discrete, net]
  disturbance.kind: [f3, f2]
runs:
  - name: full
    set: {}
  - name: full-tightened
    set: {safety.tightening: theorem1}
  # the paper's K = (9.4, 10.4) as the auxiliary law, R kept at the design's 1e5
  - name: paper-gain
    set: {controller.aux_bandwidth_radps: 3.066, controller.input_weight: given, controller.R: 100000.0}
  - name: paper-lyapunov-weights
    set: {controller.lyapunov_weights: given}
  - name: no-compensation
    set: {controller.aux_compensation: none}
  - name: no-terminal-cost
    set: {controller.terminal_cost: none}
  - name: embedding-first
    set: {controller.embedding: first}
  - name: absolute-input-cost
    set: {controller.input_cost: absolute}
  - name: paper-input-weight
    set: {controller.input_weight: given}
  - name: no-contraction
    set: {controller.contraction: "off"}
