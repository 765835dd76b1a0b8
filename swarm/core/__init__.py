"""The pure core, the lowest layer: the law and what it stands on (geometry, border expressions, the heading
frame, plans, virtual borders, the border guard, the safety filter, containment, frames, sensing, the
measures of a flight, the copter and GPS models, wind). Pure functions of their inputs: no clock, no
sockets, no files; it imports no other package of valley-swarm, and takes parameters, never the Mission."""
