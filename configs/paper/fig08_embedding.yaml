# Figure 8 (section 4.2): per-spacecraft tracking errors with and without the observer
# embedding in the prediction model (everything else as the proposed method).
extends: paper.yaml
name: fig08
description: "Fig 8: observer embedding on vs off"
runs:
  - name: embedding-on
    set: {controller.embedding: true}
  - name: embedding-off
    set: {controller.embedding: false}
