"""PyBullet simulation: scene, Panda control, motion planning, depth cameras, tasks and the episode runner."""
