# No faults.
envs: []
