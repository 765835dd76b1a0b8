"""Studies: many seeded runs of one mission over a grid, random samples or named cases (`swarm sweep`).

``loader`` reads and checks a study file, ``expand`` turns it into runs (pure), ``stats`` summarises the runs of
a cell (pure), ``table`` writes the tables, ``execute`` flies the runs on a process pool and ``plots`` draws each
figure against each varied key.
"""
