"""The MAVLink edge: the autopilot link (telemetry cache, pymavlink adapter), the autopilot's clock on
ours, the relay that injects MAVLink faults, the pilot's takeover, `swarm keys`' SETUP_SIGNING."""
