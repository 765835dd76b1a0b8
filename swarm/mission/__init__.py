"""Missions: the loader of mission files (swarm.mission.loader), its checks, and the typed Mission that
every layer above reads. Below it, nothing sees a Mission: the core takes its parameters."""
