"""plant_node."""
