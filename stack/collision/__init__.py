"""Collision geometry and distances: the arm's collision model (convex hulls), world obstacles,
signed distances with their Jacobians at every step, and the run's collision metrics."""
