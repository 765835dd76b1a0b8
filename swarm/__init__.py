"""valley-swarm: distributed sweep coverage of unknown valleys by networked UAVs."""

__version__ = "0.1.0"
