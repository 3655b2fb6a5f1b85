#!/bin/sh
# Regenerates every sweep under docs/data/sweeps/counter_streams/ (32 seeds of configs/paper.toml and one
# ablation each), with today's counter-based noise streams.  The folders one level up hold the same sweeps
# under the numpy generators that noisesel used before (commit 9b8493e and earlier reproduce them bit for
# bit); docs/reproduction.md reads its numbers there, and docs/examples/streams_check.py compares the two.
# Run from the repository's top folder:  sh docs/data/sweeps/make.sh
# A sweep whose folder already holds its runs (runs/, not committed) is only re-tabulated.
set -e
S="noisesel sweep configs/paper.toml --seeds 1-32"
D=docs/data/sweeps/counter_streams
$S --out $D/baseline
$S --out $D/V_fixed --set estimator.process_noise.estimate=false
$S --out $D/bae_zero --set controller.bae=zero
$S --out $D/bias_corrected --set estimator.bias_correction=true
$S --out $D/cumulative --set 'estimator={kind = "inverse-wishart", prior_scale = 0.03, ukf = {integrator = "heun"}, process_noise = {density = 1e-6, estimate = true}}'
$S --out $D/forgetting --set 'estimator={kind = "inverse-wishart-forgetting", forgetting = 0.99, prior_scale = 0.03, ukf = {integrator = "heun"}, process_noise = {density = 1e-6, estimate = true}}'
$S --out $D/rk4 --set estimator.ukf.integrator=rk4
$S --out $D/self_measurement --set simulation.self_signal=measurement
$S --out $D/sensor2ms --set noise.sensor_period=0.002 --set estimator.window=50
$S --out $D/transmit_estimate --set simulation.transmit=estimate
$S --out $D/transmit_measurement --set simulation.transmit=measurement
$S --out $D/window200 --set estimator.window=200
$S --out $D/window50 --set estimator.window=50
# the holdout: the headline on seeds the docs never looked at before (docs/reproduction.md, "Holdout")
noisesel sweep configs/paper.toml --seeds 33-96 --out $D/holdout_baseline
