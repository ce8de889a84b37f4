"""LatentGust training stage: the dataset factory (``training.dataset``); trainers and exporters
follow. May import ``solver_fmu`` and ``estimator_fmu`` only (ARCHITECTURE.md)."""
