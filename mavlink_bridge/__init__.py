"""mavlink_bridge: MAVLink link between the companion computer and PX4 (pymavlink based).

Modules: ``links`` (link strings, transports), ``connection`` (MavConnection,
counters), ``px4_modes`` (custom-mode encoding), ``profiles`` (setpoint
encoders), ``budget`` (serial link budget), ``companion`` (identity, streams,
command helpers).
"""
