#!/bin/sh
# Regenerates every study under docs/data/studies/ (docs/study.md); each command is the one in its
# config's header.  Run from the repository's top folder:  sh docs/data/studies/make.sh
# (about two hours on two cores; a sweep whose folder already holds its runs is resumed).
set -e
S="noisesel sweep --seeds 1-32"
D=docs/data/studies
C=configs/studies
# study 0: the strongest simple alternative (the filtered q, every neighbour) and the cost of selection
$S $C/comparators.toml --grid 'robot.model_mass_scale=0.8,1.0,1.2,1.4' --out $D/comparators_mismatch
$S $C/comparators.toml --grid 'controller.kappa=4,8,12,16' --out $D/comparators_kappa
$S $C/comparators.toml --grid 'noise.process=0.0,1e-4' --out $D/comparators_process
$S $C/comparators.toml --grid 'simulation.message_delay=0,5' --out $D/comparators_delay
# study 0 under a bias fault of follower 1
$S $C/comparators_bias.toml --grid 'faults[0].offset=0.0,0.1,0.3' --out $D/comparators_bias
# study 0b: the normalised inverse-variance weights (the Python engine: about 15 min)
$S $C/weighting.toml --out $D/weighting
# study 0c: the switching amplitude kept at its value with every neighbour (the kappa/D-matched control)
$S $C/kappa_matching.toml --out $D/kappa_matching
# study 0d: information weights (1/P_qq) for the filtered q (the Python engine: about 5 min)
$S $C/information.toml --variant filtered-all --variant filtered-selection --variant filtered-information \
   --out $D/information
# the holdout of study 0's paper regime: seeds 33-96
noisesel sweep --seeds 33-96 $C/comparators.toml --out $D/comparators_holdout
$S $C/xi.toml --grid 'selection.kind=noise-threshold,connectivity-preserving' \
   --grid 'selection.xi=0.02,0.05,0.1,0.2,0.4,0.8' --out $D/xi
$S $C/noise_ratio.toml --grid 'noise.schedule[1].R[2][0]=0.1,0.2,0.3,0.4,0.6,1.0' --out $D/noise_ratio
$S $C/detection.toml --variant with-selection --grid 'estimator.window=25,50,100,200,400' \
   --grid 'noise.schedule[1].R[2][0]=0.25,0.3,0.4,1.0' --out $D/detection
# study 3b: hysteresis, the posterior rule, T_ns and a fine R grid; the detection curves (about 10 min)
$S $C/hysteresis.toml --out $D/hysteresis
$S $C/hysteresis.toml --variant with-selection --variant without-selection --variant readmit-75 \
   --grid 'selection.period=0.001,0.01,0.1,0.5' --out $D/period
$S $C/fine_ratio.toml --variant with-selection --variant without-selection --variant readmit-75 \
   --variant posterior-1pc --grid 'noise.schedule[1].R[2][0]=0.16,0.18,0.2,0.22,0.25' --out $D/fine_ratio
# the holdout of study 3b's paper scenario: seeds 33-96
noisesel sweep --seeds 33-96 $C/hysteresis.toml --variant with-selection --variant without-selection \
   --variant readmit-75 --variant posterior-1pc --out $D/hysteresis_holdout
python docs/examples/detection_curves.py
# study 3d: noise ramps from 0.5 xi to 3 xi over 2, 5 and 10 s
$S $C/ramps.toml --variant with-selection --variant without-selection --variant readmit-75 \
   --variant posterior-1pc --grid 'noise.schedule[1].ramp=2,5,10' --out $D/ramps
# study 3e: the CUSUM on the innovation squares (the Python engine: about 10 and 30 min)
$S $C/cusum.toml --variant with-selection --variant without-selection --variant readmit-75 \
   --variant posterior-1pc --variant cusum --variant cusum-16 --out $D/cusum
$S $C/cusum_fine.toml --variant with-selection --variant without-selection --variant readmit-75 \
   --variant posterior-1pc --variant cusum --grid 'noise.schedule[1].R[2][0]=0.16,0.18,0.2,0.22,0.25' \
   --out $D/cusum_fine
$S $C/robustness.toml --grid 'controller.boundary_layer=0.0,0.001,0.01,0.05,0.1' --out $D/boundary_layer
$S $C/estimators.toml --set simulation.duration=10 \
   --grid 'estimator.kind=inverse-wishart-window,fixed,oracle,sage-husa,variational-bayes' --out $D/estimators
# every estimator x every policy (reuses the runs of the two sweeps around it when they are there)
$S $C/estimators.toml --set simulation.duration=10 \
   --grid 'estimator.kind=inverse-wishart-window,fixed,oracle,sage-husa,variational-bayes' \
   --grid 'selection.kind=noise-threshold,connectivity-preserving,oracle,inverse-variance,huber' --out $D/cross
$S $C/policies.toml --set simulation.duration=10 --variant policy \
   --grid 'selection.kind=noise-threshold,connectivity-preserving,oracle,inverse-variance,huber,all-neighbors' \
   --out $D/policies
$S $C/omni_ring8.toml --out $D/omni_ring8
$S $C/ur5_ring6.toml --out $D/ur5_ring6
$S $C/robustness.toml --grid 'noise.process=0.0,1e-6,1e-5,1e-4' --out $D/process_noise
$S $C/robustness.toml --grid 'noise.sensor_period=0.0005,0.001,0.002,0.005' --out $D/sensor_period
$S $C/robustness.toml --grid 'robot.model_mass_scale=0.8,1.0,1.1,1.2,1.4' --out $D/model_mismatch
$S $C/robustness.toml --grid 'simulation.message_delay=0,1,2,5' --out $D/message_delay
$S $C/robustness.toml --grid 'estimator.ukf.form=covariance,square-root' --out $D/filter_form
$S $C/robustness.toml --grid 'simulation.exchange=ordered,jacobi' --out $D/exchange
# study 5b: heavy-tailed, coloured and quantised sensor noise (the Huber variant on the Python engine: ~30 min)
$S $C/heavy_tails.toml --grid 'noise.distribution.kind=gaussian,student-t,outliers,ar1' --out $D/heavy_tails
$S $C/heavy_tails.toml --set 'noise.distribution.kind=student-t' --set 'noise.distribution.dof=5' \
   --out $D/heavy_tails_t5
$S $C/heavy_tails.toml --set 'noise.quantum=0.001' --out $D/heavy_tails_quantum
# study 5c: the equations as printed (errata E1, E4, B^ae as a variance, the cumulative memory)
$S $C/as_printed.toml --out $D/as_printed
# study 8: faulty and lying neighbours, on K5 and K4; 8b: lies and biases against the linear prediction
F="--variant none --variant bias --variant stuck --variant drift --variant outliers --variant byzantine"
$S $C/faults.toml $F --grid 'selection.kind=all-neighbors,noise-threshold,w-msr' --out $D/faults
$S $C/faults_k4.toml $F --grid 'selection.kind=all-neighbors,noise-threshold,w-msr' --out $D/faults_k4
$S $C/faults_slope.toml --variant none --variant lie-005 --variant lie-010 --variant lie-020 --variant lie-030 \
   --variant bias-010 --variant bias-030 --variant none-g0 --variant bias-030-g0 --out $D/faults_slope
python docs/examples/faults_table.py --trimmed
