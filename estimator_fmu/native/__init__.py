"""The Python-free estimator (``LatentGustEstimatorC.fmu``): C sources of the latent model's
networks and the EnKF (``lgn*.c``), the code generator that turns a model artifact into C
constants (:mod:`.codegen`), the variable table (:mod:`.variables`) and a ctypes binding for the
tests (:mod:`.lib`). See docs/native-estimator.md."""
