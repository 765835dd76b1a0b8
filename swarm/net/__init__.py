"""The network between the UAVs: the peer wire format, the peer table, key files, MAVLink 2 signing and the
seeded link faults. Above the core and swarm.io."""
