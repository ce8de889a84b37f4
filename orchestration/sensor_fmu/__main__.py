"""``python -m orchestration.sensor_fmu [--out build]``: build LatentGustSensor.fmu; see :mod:`.build`."""
from .build import main

raise SystemExit(main())
