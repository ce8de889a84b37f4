"""Offline training stage (issue 13): autoencoder, neural-ODE forecast, process noise Q.

    latentgust train --data data/paper --config cpu-v3 --out models/latentgust-cpu-v3
    latentgust train report models/latentgust-cpu-v3

See docs/training.md. Networks live in :mod:`estimator_fmu.networks`; artifacts in
:mod:`estimator_fmu.artifact`.
"""
