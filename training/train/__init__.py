"""Offline training stage (issue 13): autoencoder, neural-ODE forecast, process noise Q.

    latentgust train --data data/paper --config cpu --out models/latentgust-cpu-v2
    latentgust train report models/latentgust-cpu-v2

See docs/training.md. Networks live in :mod:`estimator_fmu.networks`; artifacts in
:mod:`estimator_fmu.artifact`.
"""
