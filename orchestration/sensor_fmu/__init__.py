"""The pressure-sensor model (:mod:`orchestration.sensors`) as a native FMI 2.0 co-simulation unit,
``LatentGustSensor.fmu``: C sources here (``sensor.c``, ``philox.h``), built by :mod:`.build`."""
