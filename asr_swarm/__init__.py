"""asr-swarm command line."""
