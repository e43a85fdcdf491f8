"""Every wire format and name of asr-swarm. Imports nothing else of ours (DESIGN.md §2)."""
