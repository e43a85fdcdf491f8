"""The world the robots swim in: physics, sensors, the ESC emulator, the clock, and the
sim process that serves them on the mesh (``asr-swarm sim``)."""
