"""Examples written against the public ``decide`` API (a package, so ``examples.my_planner:MyPlanner`` imports)."""
