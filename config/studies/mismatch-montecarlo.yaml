# Monte Carlo: an identified model with realistic errors, noisy quantized encoders.
# dvsa study config/studies/mismatch-montecarlo.yaml
name: mismatch-montecarlo
description: identification errors of a few percent (lognormal), encoder noise and 14-bit quantization
seed: 1
scenario: deflection-lqr-switching
controllers: [lqr, ctc]
parameters:
  I_m: {dist: lognormal, median: 1.0, sigma: 0.1}
  I_L: {dist: lognormal, median: 1.0, sigma: 0.1}
  B_m: {dist: lognormal, median: 1.0, sigma: 0.3}
  B_L: {dist: lognormal, median: 1.0, sigma: 0.3}
  K0: {dist: normal, mean: 1.0, std: 0.05}
  angle_noise: {dist: uniform, low: 0.0, high: 2.0e-4}   # rad
  encoder_counts: 16384
design: {type: montecarlo, samples: 2000}
success: {max_error_deg: 0.5}
chunk_size: 250
