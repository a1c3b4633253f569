# 2-D grid: where does each controller stop tracking as K0 and I_L are misidentified?
# dvsa study config/studies/stiffness-inertia-grid.yaml
name: stiffness-inertia-grid
description: success region over the K0 and I_L ratios, the other parameters exact
seed: 2
scenario: deflection-lqr-switching
controllers: [lqr, ctc]
parameters:
  K0: {dist: uniform, low: 0.5, high: 2.0}
  I_L: {dist: uniform, low: 0.25, high: 4.0}
design: {type: grid, steps: 41}
success: {max_error_deg: 0.5}
chunk_size: 256
