"""The mission launcher (``asr-swarm mission``): every process of one scenario, its
faults, what it sees on the mesh, its report and plots, and the process plumbing."""
