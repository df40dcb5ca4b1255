"""Real IMU recordings: vendor export readers and the importer to schema-1 sequences.

``readers``: Xsens DOT CSV, Xsens MT Manager text, the generic CSV -> ``Recording``;
``importer``: SENSORS.json, time alignment, gravity removal, Z-up -> Y-up, resampling ->
``import_imu(fmt, inputs, sensor_map, fps=30) -> (Sequence, report)``. docs/sensors.md walks
through a recording from the sensors to ``imuhoi infer``.
"""

from imuhoi_jax.io.sensors.importer import FORMATS, SENSOR_SLOTS, ZUP_TO_YUP, import_imu, load_sensor_map, resample, to_world  # noqa: F401
from imuhoi_jax.io.sensors.readers import CsvOptions, Recording, read_generic_csv, read_xsens_dot, read_xsens_mt, unwrap_ticks  # noqa: F401
