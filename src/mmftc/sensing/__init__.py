"""What a production car measures, and what the controllers are given from it: the sensor sets
and the sensor model (``sensors.py``), the vehicle state estimator (``estimator.py``), and the two
over one run of the closed loop (``production.py``).
docs/sensors.md has the figures, their sources and the measured accuracy."""

from mmftc.sensing.estimator import (
                                   Estimate,
                                   EstimatorConfig,
                                   EstimatorState,
                                   VehicleStateEstimator,
)
from mmftc.sensing.production import Production, Sensed, wheel_spin
from mmftc.sensing.sensors import (
                                   CHANNELS,
                                   PRODUCTION,
                                   SENSOR_SETS,
                                   Channel,
                                   Readings,
                                   SensorModel,
                                   SensorSet,
                                   Truth,
                                   sensor_set,
)

__all__ = ["CHANNELS", "PRODUCTION", "SENSOR_SETS", "Channel", "Estimate", "EstimatorConfig", "EstimatorState",
           "Production", "Readings", "Sensed", "SensorModel", "SensorSet", "Truth", "VehicleStateEstimator",
           "sensor_set", "wheel_spin"]
