"""valley-swarm: distributed sweep coverage of unknown valleys by networked UAVs.

The packages are layers, each importing only those below it (tests/unit/test_layers.py): swarm.core (the pure
law and what it stands on) < swarm.io < swarm.net < swarm.mission < autopilot_stub < swarm.mavlink <
swarm.node (one UAV) < swarm.run (the engine, the runner) < swarm.cli.
"""

__version__ = "0.1.0"
