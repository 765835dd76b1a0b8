"""One UAV: what it decides each period beyond the law (the planned period, the safety margins) and the
controller process that wires it to its autopilot and its peers."""
