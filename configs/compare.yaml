# All four controller variants of SPEC 8 on the f3 scenario with one command:
#   tsnr run configs/compare.yaml --jobs 2 && tsnr report results/compare-*.h5
extends: f3.yaml
name: compare
description: "dlmpc vs dlmpc-nominal vs dmpc vs auxiliary under f3"
grid:
  controller.variant: [dlmpc, dlmpc-nominal, dmpc, auxiliary]
