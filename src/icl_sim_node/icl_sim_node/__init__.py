"""PyBullet kitchen world, tasks, oracle, gymnasium env and the simulation node."""
