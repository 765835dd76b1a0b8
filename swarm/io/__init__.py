"""Files and processes: bounded reads of untrusted files, atomic writes of a run's results (and reading
trajectories back), run directories, the lifecycle of a run's processes. Above the core only."""
