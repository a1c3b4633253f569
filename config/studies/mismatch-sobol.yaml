# Sobol' sensitivity of both controllers to a wrong model: which parameter matters most?
# dvsa study config/studies/mismatch-sobol.yaml
# Model parameters are ratios controller's value / plant's true value (1 = the exact model).
name: mismatch-sobol
description: Sobol' indices of tracking error over the model mismatch of I_m, I_L, B_m, B_L, K0
seed: 16
scenario: deflection-lqr-switching     # its trajectory and the 2 -> 5 -> 7 plan (its controller is not used)
controllers: [lqr, ctc]
parameters:
  I_m: {dist: uniform, low: 0.5, high: 1.5}
  I_L: {dist: uniform, low: 0.5, high: 1.5}
  B_m: {dist: uniform, low: 0.5, high: 1.5}
  B_L: {dist: uniform, low: 0.5, high: 1.5}
  K0: {dist: uniform, low: 0.8, high: 1.2}
design: {type: sobol, base_samples: 1024}   # 1024 (5 + 2) = 7168 runs per controller
success: {max_error_deg: 0.5}
settle_band_deg: 0.05
chunk_size: 1024   # 7 chunks per controller: a chunk steps 1024 runs at once
