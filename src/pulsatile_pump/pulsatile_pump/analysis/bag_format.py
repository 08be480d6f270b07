"""The recorded topics as docs/INTERFACE.md defines them, restated for a ROS-free reader.

The analysis must not import the nodes (rclpy) nor trust the recorder's code: a bag is judged
by the contract alone. Units on topics are SI (m³/s); reports use l/min.
"""

from __future__ import annotations

from ..core.units import LPM_PER_M3S  # noqa: F401

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"

FLOW = "flow"
PERIOD_START = "period_start"
REFERENCE = "reference"
FEEDFORWARD_TABLE = "feedforward_table"
DUTY_TABLE = "duty_table"
DUTY_OFFSET = "duty_offset"
DUTY_APPLIED = "duty_applied"
PERIOD_METRICS = "period_metrics"
MODEL = "model"
STATUS = "status"
PARAMETERS = "parameters"
"""Optional String topic with the run's parameters as YAML (the recorder may also put them in
the bag's metadata custom_data)."""

INTERFACES = "pulsatile_pump_interfaces/msg/"
FLOW_SAMPLES = INTERFACES + "FlowSamples"
DUTY_SAMPLES = INTERFACES + "DutySamples"
PERIOD_START_MSG = INTERFACES + "PeriodStart"
DUTY_TABLE_MSG = INTERFACES + "DutyTable"
PERIOD_METRICS_MSG = INTERFACES + "PeriodMetrics"
CONTROLLER_STATE_MSG = INTERFACES + "ControllerState"
FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"

CONTROLLER_STATE = "controller_state"
PRESSURE_PREFIX = "pressure"
"""Pressure channels: `pressure/<channel>`, sensor_msgs/FluidPressure (Pa)."""

TYPED_TOPIC_TYPES: dict[str, str] = {
    FLOW: FLOW_SAMPLES,
    PERIOD_START: PERIOD_START_MSG,
    REFERENCE: FLOAT64_MULTI_ARRAY,
    FEEDFORWARD_TABLE: DUTY_TABLE_MSG,
    DUTY_TABLE: DUTY_TABLE_MSG,
    DUTY_OFFSET: FLOAT64,
    DUTY_APPLIED: DUTY_SAMPLES,
    PERIOD_METRICS: PERIOD_METRICS_MSG,
    CONTROLLER_STATE: CONTROLLER_STATE_MSG,
    MODEL: STRING,
    STATUS: STRING,
    PARAMETERS: STRING,
}
"""Every topic the analysis understands, by its relative name, with its type as recorded now."""

LEGACY_TOPIC_TYPES: dict[str, str] = {
    FLOW: FLOAT64_MULTI_ARRAY,
    PERIOD_START: FLOAT64_MULTI_ARRAY,
    REFERENCE: FLOAT64_MULTI_ARRAY,
    FEEDFORWARD_TABLE: FLOAT64_MULTI_ARRAY,
    DUTY_TABLE: FLOAT64_MULTI_ARRAY,
    DUTY_OFFSET: FLOAT64,
    DUTY_APPLIED: FLOAT64_MULTI_ARRAY,
    PERIOD_METRICS: FLOAT64_MULTI_ARRAY,
    MODEL: STRING,
    STATUS: STRING,
    PARAMETERS: STRING,
}
"""The same topics in the std_msgs layouts of the releases before the typed messages (bags
recorded then, and bags/samples/): [time; value] x n sample blocks, labelled arrays."""

TOPIC_TYPES = LEGACY_TOPIC_TYPES
"""The layout sample bags are written in (analysis.sample_bags): today's older layout."""

ACCEPTED_TYPES: dict[str, tuple[str, ...]] = {
    name: tuple(dict.fromkeys(t for t in (TYPED_TOPIC_TYPES.get(name), LEGACY_TOPIC_TYPES.get(name)) if t))
    for name in {**LEGACY_TOPIC_TYPES, **TYPED_TOPIC_TYPES}
}
"""Relative topic -> the types a bag may hold it in (typed first)."""

PERIODIC_RUN_TOPICS = (FLOW, PERIOD_START, REFERENCE)
"""What a periodic run (paper mode, ILC) needs to be analysed."""

IDENTIFICATION_RUN_TOPICS = (FLOW, DUTY_APPLIED)
"""What an identification run needs (no period events, no reference)."""

CUSTOM_DATA_PARAMETERS_KEY = "pulsatile_pump.parameters"
"""metadata.yaml custom_data key under which a run's parameters may be stored (YAML text)."""
