"""The run: the in-process engine (`swarm sim`), the runner of `swarm run`, the paper-style figure and the
Rerun recording. Only swarm.cli stands above it."""
