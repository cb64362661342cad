"""The pure ε*+ planner: grid, MAPS, ETM, energy model and paths. No I/O, no clocks."""
